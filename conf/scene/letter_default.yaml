# One circle placed across the LASA `heee` demonstrations [mm].
# Its centre is the demo mean at time step 15 of T=41 (load_lasa("heee", 41).positions
# .mean(0)[15] = (-15.716, 13.882)), rounded to 0.1; radius 3. Other shapes or T need
# their own obstacle: scene.obstacles=[{kind: circle, center: [x, y], radius: r}].
defaults:
  - base_scene
  - _self_

obstacles:
  - kind: circle
    center: [-15.7, 13.9]
    radius: 3.0
safety_radius: 1.0       # eps_dist [mm]
obstacle_weight: 100.0
grid_resolution: null    # null: 256 per axis in 2-D, 96 in 3-D
grid_margin: 0.25        # fraction of the demos+obstacles bounding box
