# The simulated robot with the Braitenberg controller; the recorder and the live view are
# listed and start with --only (or enabled: true). Start with
#   ros2 launch khepera_ros2cli sim_pipeline.yaml
#   ros2 run khepera_ros2cli bringup sim_pipeline.yaml --only sim,controller,recorder
nodes:
  sim:
    parameters:
      world: thesis_maze
      real_time_factor: 1.0
      camera_enabled: false
  controller:
    parameters:
      base_speed: 10.0
  recorder:
    enabled: false
    parameters:
      output: bag
  foxglove:
    enabled: false
