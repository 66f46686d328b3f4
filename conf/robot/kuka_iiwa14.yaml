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
# Where the iiwa stands for pick_place: 0.05 m in front of the table's front edge on a 0.3 m
# pedestal, facing the boxes (base_rpy null: the task's yaw of +90 deg). At the task's
# standard placement (0, -0.3, 0.12) (tasks/robot_setup.py) the arm is nearly stretched at the
# boxes (0.86 of 0.95 m reach) and cannot bend over an obstacle: the largest whole-arm
# clearance with the flange within 1 cm of a box (gradient search, 128-512 starts) is
# < 0 for every box of setting B and for boxes 3 and 4 of D, so no default could reach
# them collision-free. From here: B +0.014..+0.025 m, D +0.012..+0.076 m (C's box 5 stays
# blocked by C's obstacle). 5 cm closer (y = -0.15) loses setting B's path (c.-f. 0.001).
base: [0.0, -0.2, 0.3]
base_rpy: null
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
# End-effector goal term of the joint-space reward (tasks/joint.py; docs/design-notes.md):
# penalty 100 per step and std beyond 3 std (Mahalanobis) of the demos' positions at the
# grasp (step 0) and the drop (step -1). Without it the arm got around the obstacles of B
# and D by moving the flange 0.15 / 0.34 m off the demos' end, and (with plain IK) started
# 0.15-0.19 m from the grasp. The start term needs clearance_ik: with plain IK the demos'
# grasp posture collides in B and D and the hinge collapsed the start variance.
goal_weight: 100.0
goal_threshold: 3.0
goal_steps: [0, -1]
goal_min_std: 0.005  # [m], added to the demos' spread at those steps
# ProMP stage: re-optimise a conditioned ProMP against the whole-arm reward (at most these
# iterations, done at the first iterate that clears the arm; tasks/joint_promp.py
# refine_conditioned) when fewer than 0.99 of its samples are clear and within the limits
# and the goal is reachable (conditioned.box_k.refined). Box 4 whole-arm c.-f. on C, when
# the optimised ProMP itself was conditioned: 0.476 -> 0.999.
refine_iterations: 30
# Whole-arm-aware IK of the demonstrations (robots/ik.py ClearanceIK, issue 15): the grasp
# posture from a clearance search over 256 starts, every demo posture moved in the arm's
# null space towards 6 cm sphere clearance; the conditioned ProMPs' goal postures are
# searched the same way. With plain IK (null) every demo's grasp posture collides in B and
# D (forearm 3-6 cm inside the obstacle) and the arm never reaches the ball.
clearance_ik: 0.06     # [m]
