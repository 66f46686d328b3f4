# One circle placed across the demonstrations of the chosen letter [mm]: on the demo mean
# at phase 0.375 (time step 15 of T=41; for LASA heee (-15.716, 13.882)), radius 3, so
# task.shape=Worm gets the obstacle on Worm's mean. An explicit centre overrides it:
# scene.obstacles.0.center=[x, y], or scene.obstacles=[{kind: circle, center: [x, y], radius: r}].
defaults:
  - base_scene
  - _self_

obstacles:
  - kind: circle
    center: null          # null: on the demo mean at phase on_demo_mean
    on_demo_mean: 0.375
    radius: 3.0
safety_radius: 1.0       # eps_dist [mm]
obstacle_weight: 100.0
grid_resolution: null    # null: 256 per axis in 2-D, 96 in 3-D
grid_margin: 0.25        # fraction of the demos+obstacles bounding box
