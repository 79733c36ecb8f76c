# The paper's Table 1 exactly (Hailemichael et al.), completed with the data in models/data.
# C_d = 0.08 is as printed; it is very likely a typo (see data/PROVENANCE.md): use `realistic` for
# physically plausible fuel figures. Reports state which set was used.
name: paper
description: "Paper Table 1: A 7.71 m2, C_d 0.08 (as printed), r_w 0.498 m, f 0.015, mass 5-10 t, radar 350 m"
vehicle:
  mass_min_kg: 5000
  mass_max_kg: 10000
  frontal_area_m2: 7.71
  drag_coefficient: 0.08
  wheel_radius_m: 0.498
  rolling_resistance: 0.015
  air_density_kgpm3: 1.225 # ISA sea level, 15 degC (the paper gives no value)
  gravity_mps2: 9.81
engine:                    # VECTO generic 175 kW, 6.871 L diesel
  full_load_csv: engine/vecto_generic_175kW_fullload.csv
  fuel_map_csv: engine/vecto_generic_175kW_fuelmap.csv
  idle_speed_rpm: 600      # VECTO engine file
  governor_speed_rpm: 2600 # full-load torque reaches zero there
  grid_speed_step_rpm: 100
  grid_torque_step_nm: 20
transmission:              # Eaton Fuller RTLO-12610B 10-speed (NREL ADVISOR), DS-402 axle
  gear_ratios: [11.706, 8.20, 6.06, 4.49, 3.32, 2.46, 1.82, 1.35, 1.00, 0.74]
  final_drive_ratio: 4.33
  efficiency: 0.92         # ADVISOR's figure for this gearbox
  shift_time_s: 1.0        # AMT traction interruption; half the 2 s of VECTO's generic MT
brakes:
  max_deceleration_mps2: 5.0  # UN R13 minimum service-brake performance for N2/N3 trucks
fuel:
  diesel_density_kgpl: 0.85   # US No. 2 diesel, for MPG
simulation:
  integration_step_s: 0.025   # fixed RK4 step inside fmi2DoStep (4 per 0.1 s); communication steps are multiples
sensor:
  radar_range_m: 350
