# The example system of Sondkar & Kahraman, "A dynamic model of a double-helical planetary
# gear set", Mechanism and Machine Theory 70 (2013) 157-174: Tables 1 and 2, four equally
# spaced planets, stationary carrier.
#
# Every dimensional value carries its unit; the loader converts to SI. Values marked
# [paper] are the paper's; values marked [chosen] are not in the paper and were chosen as
# docs/model.md ("The paper's example") explains, each with its reason.
name: sondkar-kahraman-2013-example
description: Sondkar & Kahraman (2013) Tables 1-2, N = 4, stationary carrier

planets:
  count: 4                       # [paper] equally spaced (angles default to 360/N steps)

tooth_geometry:
  normal_module: 1.81 mm         # [paper]
  helix_angle: 21.5 deg          # [paper]
  normal_pressure_angle: 22.5 deg  # [paper]
  sun_left_side_hand: right      # [chosen] not stated; frequencies do not depend on it

operation:
  sun_torque: ccw                # [chosen] Eq. (1) upper branch
  held_member: carrier           # [paper] stationary carrier
  # planet_spin defaults to the opposite of the sun torque (the sun drives)

sun:
  teeth: 47                      # [paper]
  base_radius: 41.8 mm           # [paper]
  mass: 2.4 kg                   # [paper] whole gear: both halves and connecting structure
  face_width: 30 mm              # [chosen] per side
  gap: 20 mm                     # [chosen] between the two helices
  connecting_structure:          # [paper] Fig. 5: D_g and D_b
    outer_diameter: 75 mm
    inner_diameter: 30 mm
  support:                       # on the middle node (Eq. 17g, h)
    y: 100 N/um                  # [paper]
    x: 100 N/um                  # [paper]
    z: 3000 N/um                 # [chosen] axially located sun
    theta_y: 5e6 N*m/rad         # [paper]
    theta_x: 5e6 N*m/rad         # [paper]
    theta_z: 0 N*m/rad           # [paper] free to rotate

planet:
  teeth: 39                      # [paper]
  base_radius: 34.7 mm           # [paper]
  mass: 0.73 kg                  # [paper]
  face_width: 30 mm              # [chosen]
  gap: 20 mm                     # [chosen]
  connecting_structure:          # [paper] D_g and D_b
    outer_diameter: 64 mm
    inner_diameter: 42 mm

ring:
  teeth: 125                     # [paper]
  base_radius: 111.2 mm          # [paper]
  mass: 6.8 kg                   # [paper]
  face_width: 30 mm              # [chosen]
  gap: 20 mm                     # [chosen]
  connecting_structure:          # [paper] inner D_g, outer D_o
    outer_diameter: 263.8 mm
    inner_diameter: 250 mm
  support:
    y: 1000 N/um                 # [paper]
    x: 1000 N/um                 # [paper]
    z: 53.6 N/um                 # [chosen] fits Table 3's 987 Hz
    theta_y: 10e6 N*m/rad        # [paper]
    theta_x: 10e6 N*m/rad        # [paper]
    theta_z: 0 N*m/rad           # [paper]

carrier:
  mass: 14.4 kg                  # [paper]
  connecting_structure: rigid    # [chosen] carrier plates and posts as one rigid body
  support:                       # [chosen] stationary carrier: grounded
    y: rigid
    x: rigid
    z: rigid
    theta_y: rigid
    theta_x: rigid
    theta_z: rigid

planet_bearing:                  # per side (Eq. 11)
  radial: 100 N/um               # [paper]
  axial: 23 N/um                 # [chosen] fits Table 3's 3166 Hz
  tilt: 5e6 N*m/rad              # [paper]

meshes:
  sun_planet_stiffness: 564 N/um   # [paper]
  ring_planet_stiffness: 531 N/um  # [paper]
  stiffness_basis: transverse    # [chosen] load-distribution stiffness in the transverse plane
  contact_point: pitch_point     # [chosen] rigid-body motions strain-free

transmission_error:              # [paper] Table 2
  sun_planet:
    - {amplitude: 0.405 um, phase: -0.769 rad}
    - {amplitude: 0.088 um, phase: -1.299 rad}
  ring_planet:
    - {amplitude: 0.483 um, phase: -0.709 rad}
    - {amplitude: 0.135 um, phase: -1.543 rad}
  ring_to_sun_phase: 0 rad       # [chosen] γ_rs not given for the example
  stagger: 0 rad                 # γ_stg; the paper shows 0, π/2 and π

damping:                         # [paper] C = εK + ηM
  model: proportional
  stiffness_coefficient: 1.35e-6 s
  mass_coefficient: 50 1/s

model:
  beam_theory: timoshenko        # [chosen] stubby shafts (length/diameter ~0.7); the paper: Euler
