# A stand-in for an OEM's vehicle FMU (issue 7): another truck, built by our own builder with other
# variable names and units (models/variants.py), 6 gears, a first-order engine-torque lag and no
# FMU-state support. Its data: the VECTO generic 6-speed MT (data/transmission/vecto_generic_MT_6.json),
# VECTO generic class-2 rigid truck tyres 265/70 R19.5 and rolling resistance; the same 175 kW engine.
name: oem_demo
description: "OEM stand-in: 6-speed VECTO MT, final drive 4.18, r_w 0.43 m, f 0.0075, C_d 0.63, torque lag 0.3 s"
vehicle:
  mass_min_kg: 5000
  mass_max_kg: 10000
  frontal_area_m2: 7.71
  drag_coefficient: 0.63   # CdA = 4.86 m2; VECTO generic class-2 rigid truck: 4.83 m2
  wheel_radius_m: 0.43      # 265/70 R19.5: 866 mm diameter unloaded, ~0.43 m dynamic
  rolling_resistance: 0.0075 # VECTO RRC of the driven axle's tyres
  air_density_kgpm3: 1.225 # ISA sea level, 15 degC (the paper gives no value)
  gravity_mps2: 9.81
engine:                    # VECTO generic 175 kW, 6.871 L diesel
  full_load_csv: engine/vecto_generic_175kW_fullload.csv
  fuel_map_csv: engine/vecto_generic_175kW_fuelmap.csv
  idle_speed_rpm: 600      # VECTO engine file
  governor_speed_rpm: 2600 # full-load torque reaches zero there
  grid_speed_step_rpm: 100
  grid_torque_step_nm: 20
  torque_lag_s: 0.3        # first-order lag; VECTO's full-load PT1 constants are 0.2-0.65 s
transmission:              # VECTO generic 6-speed MT (reference gearbox in data/transmission)
  gear_ratios: [6.7, 3.8, 2.29, 1.48, 1.0, 0.73]
  final_drive_ratio: 4.18
  efficiency: 0.95         # assumed: VECTO's gear loss maps are not in shared/data
  shift_time_s: 2.0        # VECTO's traction interruption for this MT
brakes:
  max_deceleration_mps2: 5.0  # UN R13 minimum service-brake performance for N2/N3 trucks
fuel:
  diesel_density_kgpl: 0.85   # US No. 2 diesel, for MPG
simulation:
  integration_step_s: 0.025   # fixed RK4 step inside fmi2DoStep (4 per 0.1 s); communication steps are multiples
sensor:
  radar_range_m: 350
