# One service per node, in separate containers, finding each other over DDS.
# The nodes share the network namespace of `graph`, which sits on a private, internal network:
# DDS discovery stays on that namespace's loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST),
# nothing leaves it. Outputs land in ../outputs/compose/. No executor lockstep between containers: the
# simulator waits for the ground station and the recorder, sends at most 25 echo blocks per second and
# steps every 20 ms (1 s steps at real_time_factor 50), as haps_bringup/multiprocess.py explains.
#   docker compose -f docker/compose.yaml up --build
name: haps-sar

x-node: &node
  image: haps-sar
  build: {context: .., dockerfile: docker/Dockerfile}
  network_mode: "service:graph"
  depends_on: [graph]
  environment:
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    ROS_DOMAIN_ID: "7"
  volumes:
    - ../outputs/compose:/opt/haps/outputs/compose

services:
  graph:
    image: haps-sar
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["sleep", "infinity"]
    environment:
      ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    networks: [private]

  recorder:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/haps_bringup/recorder --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml -p output_path:=outputs/compose/mission.mcap"]

  planner:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/haps_planner/planner --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml"]

  ground_station:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/ground_station/ground_station --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml -p ground_station.output_dir:=outputs/compose"]

  platform_sim:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/haps_sim/platform_sim --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml -p platform_sim.min_echo_subscribers:=2 -p platform_sim.max_echo_rate_hz:=25.0 -p platform_sim.real_time_factor:=50.0"]

networks:
  private:
    internal: true
