# Signal map of the box_demo variant FMU (fmu/build/box_demo.fmu): canonical signal -> FMU variable.
# Dotted names and US/mixed units (mph, miles, 1/min, g/h, degrees); it declares its air density and
# axle ratio, so identification reads them instead of assuming them (oem_demo declares neither).
description: "Box-truck demo: dotted names, mph, miles, 1/min, g/h, degrees"
signals:
  wheel_torque_request: {variable: Ctrl.WheelTorqueDemand, unit: N.m}
  road_grade: {variable: Env.RoadGradeAngle, unit: deg}
  gear_request: Ctrl.GearDemand
  vehicle_mass: {variable: Chassis.GrossMass, unit: kg}
  air_density: {variable: Env.AirDensity, unit: kg/m3}
  final_drive_ratio: {variable: Axle.Ratio, unit: "1"}
  vehicle_speed: {variable: Chassis.Speed, unit: mph}
  vehicle_acceleration: {variable: Chassis.Accel, unit: m/s2}
  distance: {variable: Chassis.Odometer, unit: mi}
  engine_speed: {variable: Engine.Speed, unit: 1/min}
  engine_torque: {variable: Engine.Torque, unit: N.m}
  engine_max_torque: {variable: Engine.TorqueLimit, unit: N.m}
  fuel_rate: {variable: Engine.FuelFlow, unit: g/h}
  fuel_mass: {variable: Engine.FuelConsumed, unit: kg}
  wheel_torque: {variable: Driveline.WheelTorque, unit: N.m}
  gear: Gearbox.Gear
  shift_in_progress: Gearbox.Shifting
  gear_refused: Gearbox.DemandRejected
