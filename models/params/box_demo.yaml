# A second OEM stand-in (issue 16), other than oem_demo in every number it can be: a class-4 box truck
# (FASTSim 2.1.5's Class 4 box truck body: data/vehicles/fastsim_class4_box_truck.csv) with the Eaton
# Fuller RT-11710B 10-speed direct gearbox and DS-404 axle (data/transmission/gear_ratio_sets.json),
# the same 175 kW engine (the only engine data we have) with a slower torque lag, and drag computed
# with rho = 1.2 kg/m3, which the FMU declares. Built by `ecoassist build-fmu --variant box_demo`.
name: box_demo
description: "OEM stand-in 2: class-4 box truck, RT-11710B 10-speed, final drive 4.11, r_w 0.386 m, torque lag 0.45 s"
vehicle:
  mass_kg: 6500            # FASTSim class-4 box truck test mass 6590 kg, rounded
  mass_min_kg: 5000
  mass_max_kg: 7200        # class 4: GVW up to 16 000 lb (7.26 t)
  frontal_area_m2: 8.686   # FASTSim class-4 box truck
  drag_coefficient: 0.608  # FASTSim class-4 box truck; C_d*A = 5.28 m2
  wheel_radius_m: 0.386    # FASTSim class-4 box truck
  rolling_resistance: 0.0085 # assumed: between VECTO's 0.0075 and the paper's 0.015
  air_density_kgpm3: 1.2   # 20 degC at sea level; declared by the FMU (Env.AirDensity)
  gravity_mps2: 9.81
engine:                    # VECTO generic 175 kW, 6.871 L diesel
  full_load_csv: engine/vecto_generic_175kW_fullload.csv
  fuel_map_csv: engine/vecto_generic_175kW_fuelmap.csv
  idle_speed_rpm: 600
  governor_speed_rpm: 2600 # full-load torque reaches zero there
  grid_speed_step_rpm: 100
  grid_torque_step_nm: 20
  torque_lag_s: 0.45       # first-order lag, in VECTO's PT1 range 0.2-0.65 s (oem_demo: 0.3 s)
  brake_blending: false    # a different actuator from oem_demo's: the brakes answer the request only, so
                           # the engine's torque falls with the lag too (a release lag for identification
                           # to find and the ECBF to model: its relative-degree-3 rows)
transmission:              # Eaton Fuller RT-11710B 10-speed direct (NREL ADVISOR), DS-404 axle
  gear_ratios: [14.78, 11.00, 8.17, 6.00, 4.46, 3.31, 2.46, 1.83, 1.34, 1.00]
  final_drive_ratio: 4.11
  efficiency: 0.92         # ADVISOR's figure for this gearbox
  shift_time_s: 1.5        # assumed AMT interruption (oem_demo: 2 s, the built-in truck: 1 s)
brakes:
  max_deceleration_mps2: 6.0  # assumed: above the UN R13 minimum of 5 m/s2
fuel:
  diesel_density_kgpl: 0.84   # EN 590 diesel, 15 degC
simulation:
  integration_step_s: 0.025
sensor:
  radar_range_m: 250
