# The whole system as containers: a Zenoh router, the server, and one simulated rig (CAN hub,
# simulator, controller). Only the server's port is published, on loopback; put a TLS proxy in
# front of it for a site. Secrets come from the environment (.env next to this file):
#   JUMBO_SECRET_KEY=<long random>   JUMBO_ZENOH_PASSWORD=<long random>
#   docker compose -f docker/compose.yaml up --build
name: jumbo
services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["--cfg", "mode:\"router\"", "--cfg", "scouting/multicast/enabled:false", "--cfg", "listen/endpoints:[\"tcp/0.0.0.0:7447\"]", "--cfg", "transport/auth/usrpwd/dictionary_file:\"/etc/zenoh/users.txt\""]
    volumes:
      - ./zenoh-users.txt:/etc/zenoh/users.txt:ro
    networks: [rig]
  server:
    build: {context: .., dockerfile: docker/Dockerfile, target: server}
    environment:
      JUMBO_SECRET_KEY: ${JUMBO_SECRET_KEY:?set JUMBO_SECRET_KEY}
      JUMBO_ZENOH_MODE: client
      JUMBO_ZENOH_CONNECT: '["tcp/zenohd:7447"]'
      JUMBO_ZENOH_USER: console
      JUMBO_ZENOH_PASSWORD: ${JUMBO_ZENOH_PASSWORD:?set JUMBO_ZENOH_PASSWORD}
      JUMBO_RIG_IDS: '["r1"]'
      JUMBO_VIEWER: "true"
    ports: ["127.0.0.1:8000:8000"]
    volumes: [server-data:/data]
    depends_on: [zenohd]
    networks: [rig]
  hub:
    build: {context: .., dockerfile: docker/Dockerfile, target: sim}
    command: ["jumbo", "hub", "--host", "0.0.0.0", "--port", "54700"]
    cap_add: [SYS_NICE]  # the rig-side loops ask for SCHED_FIFO (controller/realtime.py)
    networks: [can]
  sim:
    build: {context: .., dockerfile: docker/Dockerfile, target: sim}
    command: ["jumbo", "sim", "plans/traelen.json", "--can-channel", "ws://hub:54700", "--face", "rough"]
    depends_on: [hub]
    cap_add: [SYS_NICE]
    networks: [can]
  controller:
    build: {context: .., dockerfile: docker/Dockerfile, target: controller}
    command: ["jumbo", "controller", "--rig-id", "r1", "--can-interface", "remote", "--can-channel", "ws://hub:54700",
              "--zenoh-mode", "client", "--connect", "tcp/zenohd:7447", "--journal", "/data/r1.journal"]
    environment:
      JUMBO_ZENOH_USER: rig-r1
      JUMBO_ZENOH_PASSWORD: ${JUMBO_ZENOH_PASSWORD:?set JUMBO_ZENOH_PASSWORD}
    volumes: [controller-data:/data]
    cap_add: [SYS_NICE]
    depends_on: [zenohd, sim]
    networks: [rig, can]
networks:
  rig: {}
  can: {internal: true}
volumes:
  server-data: {}
  controller-data: {}
