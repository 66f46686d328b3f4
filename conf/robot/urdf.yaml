# Any serial arm from a URDF (plain URDF in metres; expand xacro first):
#   python experiments/optimize.py task=pick_place robot=urdf robot.urdf=path/arm.urdf \
#       robot.ee_link=tool0 [robot.spheres=arm_spheres.yaml] [robot.base=[x,y,z]]
# Without robot.spheres, spheres of radius sphere_radius are fitted along the links
# (tools/fit_spheres.py writes such a file to edit).
defaults:
  - base_robot
  - _self_

name: urdf
urdf: null             # required: path of the .urdf
ee_link: null          # required: the end-effector link (the demos are its positions)
spheres: null
sphere_radius: 0.05    # [m]
sphere_spacing: null   # null: = sphere_radius
base: null             # null: the task's standard placement (tasks/robot_setup.py)
base_rpy: null
q0: null               # null: the middle of the joint limits
normalization: demos
limit_margin: 0.05     # [rad]
limit_weight: 100.0
self_collision_weight: 0.0
max_ik_residual: 0.001 # [m]
min_joint_std: 0.01    # [rad]
ik_samples: 100
