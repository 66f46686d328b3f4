# ProMP on the optimised distribution, conditioned on goals (seed chapter 4);
# see torch_demoopt/promp/pipeline.py. Runs when the task has goals (pick_place).
defaults:
  - base_promp
  - _self_

enabled: true
n_basis: null           # Gaussian basis functions per DoF; null = T: the ProMP keeps the optimised
                        # distribution; fewer smooth it and move the rest into sigma_y
width: null             # null: spacing of the centres squared
ridge: 1.0e-6
sigma_w_reg: 1.0e-6
condition_on: [4]       # box numbers (1-based); box 4 was never demonstrated
observation_std: 0.001  # [m], std of the end-point observation
phase: 1.0              # 1.0 = end point
samples: 1000           # samples per conditioned ProMP for its metrics
blend: null             # a goal switch, e.g. {from: 2, to: 4, at: 0.5, width: 0.2}: the ProMP
                        # conditioned on box 2 blended into the one on box 4 around phase 0.5
duration: 1.0           # [s] from phase 0 to 1: the time base of the ProMPs' velocities
