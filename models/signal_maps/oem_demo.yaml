# Signal map of the oem_demo variant FMU (fmu/build/oem_demo.fmu): canonical signal -> FMU variable.
# canonical_SI = factor * fmu_value + offset; the factor follows from the units when it is omitted.
description: "OEM demo truck: names and units of a typical OEM vehicle FMU"
signals:
  wheel_torque_request: {variable: TqWhlReq, unit: kN.m}
  road_grade: {variable: RoadSlope, unit: "%"}
  gear_request: GearReq
  vehicle_mass: {variable: VehMass, unit: t}
  vehicle_speed: {variable: VehSpd, unit: km/h}
  vehicle_acceleration: {variable: VehAccel, unit: m/s2}
  distance: {variable: Odometer, unit: km}
  engine_speed: {variable: EngSpd, unit: rpm}
  engine_torque: {variable: EngTq, unit: N.m}
  engine_max_torque: {variable: EngTqMax, unit: N.m}
  fuel_rate: {variable: FuelFlow, unit: kg/h}
  fuel_mass: {variable: FuelUsed, unit: kg}
  wheel_torque: {variable: TqWhl, unit: kN.m}
  gear: GearAct
  shift_in_progress: ShiftActv
  gear_refused: GearReqRej
