# The Franka Emika Panda hand in place of the YuMi-like default: labels, planners and the simulated hand
# all take it (`--config panda`). Sources: Franka's datasheet (80 mm stroke, 70 N continuous grasping
# force, 0.73 kg hand), franka_description (TCP 103.4 mm from the flange, finger joints 58.4 mm: pads
# centred 45 mm from the hand body); sizes marked "estimate" are read off its hand and finger meshes.
grasps:
  finger_force_limit_n: 70.0      # datasheet: 70 N continuous
  gripper:
    max_width_m: 0.08             # datasheet: 80 mm stroke
    finger_length_m: 0.054        # franka_description: pad centre 45 mm from the hand, pad 18 mm (estimate)
    pad_length_m: 0.018           # estimate: the rubber fingertip pad
    finger_width_m: 0.02          # estimate
    finger_thickness_m: 0.01      # estimate
    palm_width_m: 0.204           # estimate: the hand body along the closing axis
    palm_thickness_m: 0.063       # estimate: the hand body across it
    palm_height_m: 0.058          # franka_description: 58.4 mm from the flange to the finger joints
sim:
  gripper:
    palm_mass_kg: 0.73            # datasheet: 0.73 kg hand
    finger_mass_kg: 0.015         # estimate
    finger_force_n: 70.0          # datasheet: 70 N continuous
    finger_speed_m_s: 0.05        # datasheet: 0.1 m/s closing speed of the two fingers together
  solver_iterations: 200          # 70 N squeezes need them: at pybullet's 50 the fingers sink 2 mm into a 5.7 mm
                                  # square-bowl rim and it slips (2 of 23 label grasps, seed 1); at 200 it holds
