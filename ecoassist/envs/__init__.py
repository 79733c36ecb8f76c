"""The car-following task on gymnasium's registry: `EcoAssist/TruckFollowing-v0`, registered on
`import ecoassist`, is assembled from a few keywords (`truck_following`); `BoxAction` gives its hybrid
action as one Box (`box_action`)."""
