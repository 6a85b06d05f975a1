# One service per node, in separate containers, finding each other over DDS.
# The nodes share the network namespace of `graph`, which sits on a private, internal network:
# DDS discovery stays on that namespace's loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST),
# nothing leaves it. Outputs land in ../outputs/compose/. No executor lockstep between containers: the
# simulator's flow control (haps_interfaces.flow, platform_sim.flow_consumers in the params file) holds sim
# time until the ground station, the recorder and the planner are up and never runs more than its flow window
# ahead of their acknowledgements on flow/ack (the planner holds it while it re-plans from the flown state), so no
# pacing flags are needed.
# Overrides name their node (-p node:name:=value) after --params-file: rcl applies parameter entries in the
# order they were created, so a plain -p, merged into the file's earlier `/**` entry, loses against the
# file's `/**/ground_station` entry; a node-named -p after the file is a later entry and wins.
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
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/haps_bringup/recorder --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml -p recorder:output_path:=outputs/compose/mission.mcap"]

  planner:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/haps_planner/planner --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml"]

  ground_station:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/ground_station/ground_station --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml -p ground_station:ground_station.output_dir:=outputs/compose"]

  platform_sim:
    <<: *node
    command: ["bash", "-c", ". scripts/bootstrap.sh && exec ros_ws/install/lib/haps_sim/platform_sim --ros-args --params-file ros_ws/src/haps_model/config/haps_mission.yaml"]

networks:
  private:
    internal: true
