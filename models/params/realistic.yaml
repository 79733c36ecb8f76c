# The paper's Table 1 with a realistic drag coefficient (see data/PROVENANCE.md): C_d 0.63 gives
# C_d*A = 4.86 m2, close to the VECTO generic class-2 rigid truck (4.83 m2).
name: realistic
description: "Paper Table 1 with a realistic C_d of 0.63 (CdA 4.86 m2, near VECTO class-2 rigid truck 4.83 m2)"
vehicle:
  mass_min_kg: 5000
  mass_max_kg: 10000
  frontal_area_m2: 7.71
  drag_coefficient: 0.63   # CdA = 4.86 m2; VECTO generic class-2 rigid truck: 4.83 m2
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
