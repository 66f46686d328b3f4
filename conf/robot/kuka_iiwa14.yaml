# KUKA LBR iiwa 14 R820 (torch_demoopt/assets/kuka_iiwa14: URDF, 20 collision spheres on
# links 1-7 and the flange). The demonstrations are positions of the flange
# (iiwa_link_ee), orientation free; metres.
#   python experiments/optimize.py task=pick_place scene=pick_place_d robot=kuka_iiwa14 space=joint
defaults:
  - base_robot
  - _self_

name: kuka_iiwa14
urdf: null             # null: the shipped iiwa14.urdf
ee_link: iiwa_link_ee
spheres: null          # null: the shipped spheres.yaml
base: null             # null: the task's standard placement (pick_place: (0, -0.3, 0.12),
base_rpy: null         # in front of the table on a pedestal, facing the boxes; tasks/joint.py)
# IK start of the first demo point, in the base frame: A2 tipped forward, A4 folded, A6
# tilting the flange down: an elbow-up pose reaching forward and down (+x of the base).
# From it the IK'd pick-and-place demos stay >= 0.2 rad inside every limit (A2, A4, A6:
# +-120 deg) with the standard base; starting with A4 folded further (-1.7) runs A4 into
# its limit at the grasp.
q0: [0.0, 0.9, 0.0, -1.0, 0.0, 1.2, 0.0]
normalization: demos
limit_margin: 0.05     # [rad]
limit_weight: 100.0
self_collision_weight: 0.0
max_ik_residual: 0.001 # [m]
# Clearance of the collision spheres beyond their surface [m] (eps of eq. 3.2 for the whole
# arm). The spheres already enclose the links and the flange with margin, so 3 cm; the
# pick-and-place scenes' 5 cm is room around a bare wrist *point*. Measured with 5 cm here:
# setting C 0.985 instead of 0.968 whole-arm collision-free, but D pushed to its joint
# limits (joint_limit_rate 0.997 < 0.999).
safety_radius: 0.03
min_joint_std: 0.01    # [rad]
ik_samples: 100
