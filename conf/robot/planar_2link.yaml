# Planar two-link arm for the letters (seed section 3.3, Figs. 3.18-3.23).
# Lengths in the letters' units, mm: LASA letters lie within about +-45 mm of the origin.
# With two 100 mm links and the task's standard base at (70, -85) mm turned by +90 deg
# (robot.base: null, torch_demoopt/tasks/robot_setup.py) every letter point is 47-174 mm from
# the base: inside the reachable annulus 0-200 mm, away from its borders (where IK is
# singular).
#   python experiments/optimize.py task=letter robot=planar_2link space=joint
defaults:
  - base_robot
  - _self_

name: planar_2link
l1: 100.0              # [mm]
l2: 100.0              # [mm]
# IK branch: auto | up (q2 <= 0) | down (q2 >= 0). The seed does not say which branch its
# arm used. Which branch keeps link 2 off an obstacle depends on the letter and where the
# obstacle sits: with the standard base (lower right of the letters) "up" lets link 2 lie
# over the obstacle of GShape and Sshape for many steps (whole-arm collision-free 0.92 and
# 0.81, KL 2200-3400, the letter bent out of shape), "down" that of JShape and Snake.
# auto takes, for all demos and steps alike, the branch whose IK'd demos the whole-arm
# reward penalises less (tasks/joint_problem.py `whole_arm_elbow`; docs/design-notes.md,
# "The planar letter arm in joint space"); the log says which and why.
elbow: auto
base: null             # null: [70, -85] [mm]; or [x, y] [mm]
base_rpy: null         # null: [1.5708] (+90 deg); or [yaw] [rad]
q0: null
spheres: null          # null: circles fitted along both links, radius/spacing below
sphere_radius: 2.0     # [mm], the links' half-width
sphere_spacing: 4.0    # [mm]; an obstacle of radius >= 2 mm cannot pass between two circles
normalization: demos
limit_margin: 0.05     # [rad]
limit_weight: 100.0
self_collision_weight: 0.0
max_ik_residual: 0.01  # [mm]
min_joint_std: 0.01    # [rad]
ik_samples: 100
