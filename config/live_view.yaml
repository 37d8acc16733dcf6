# ros2 run sculpt_bringup live_view --ros-args --params-file config/live_view.yaml
live_view:
  ros__parameters:
    cell_config: cell.yaml          # the cell: stage, cameras, base frame (config/ relative)
    host: 0.0.0.0                   # the address the page is served on (0.0.0.0: every interface, the lab's network)
    port: 8080                      # the page's TCP port: http://<this machine>:8080
