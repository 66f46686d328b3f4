# Planar two-link arm for the letters (seed section 3.3, Figs. 3.18-3.23).
# Lengths in the letters' units, mm: LASA letters lie within about +-45 mm of the origin.
# With two 100 mm links and the task's standard base at (70, -85) mm turned by +90 deg
# (robot.base: null, torch_demoopt/tasks/joint.py) every letter point is 47-174 mm from
# the base: inside the reachable annulus 0-200 mm, away from its borders (where IK is
# singular).
#   python experiments/optimize.py task=letter robot=planar_2link space=joint
defaults:
  - base_robot
  - _self_

name: planar_2link
l1: 100.0              # [mm]
l2: 100.0              # [mm]
# IK branch: up (q2 <= 0) | down (q2 >= 0). The seed does not say which branch its arm
# used. With the standard base (lower right of the letters) "down" puts the elbow to the
# right, so link 2 reaches across the letter from the right and lies over an obstacle
# inside a letter for many steps: on JShape at 25% of the demo points (steps 13-38) the
# IK'd arm collides, against 12.5% (steps 9-18) with "up", and the joint-space run could
# not get the links off the obstacle (whole-arm collision-free 0.02). Measured on the 10
# standard letter scenes (benchmarks/joint_space.py, global consensus, seed 0), whole-arm
# collision-free >= 0.99: down 6/10 (JShape 0.020), up 8/10 (JShape 1.000), measured
# before the global consensus got its one-step margin (docs/design-notes.md, "The planar
# letter arm in joint space"); with it, up reaches 10/10 at seed 0
# (benchmarks/joint_space.md).
elbow: up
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
