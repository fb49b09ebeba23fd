# The whole system as containers: a Zenoh router, the server, and one simulated rig (CAN hub,
# simulator, controller). Only the server's port is published, on loopback; put a TLS proxy in
# front of it for a site. The rig link is as `jumbo up --router` runs it: TLS to the router,
# one Zenoh identity per service, the router's access control, commands signed by the command
# key. Make the secrets once, next to this file, then start:
#   jumbo secrets docker/secrets --rig r1 --router-host router
#   chown -R 10001 docker/secrets   # the images' user; the files stay 0600
#   JUMBO_SECRET_KEY=$(cat docker/secrets/secret.key) docker compose -f docker/compose.yaml up --build
# (`make test-deploy` does all of it with podman, checks it as an attacker would, and stops it:
# docker/deploy.py.)
# Each service mounts only the secret files it needs.
name: jumbo
services:
  router:
    image: localhost/jumbo-console:server
    build: {context: .., dockerfile: docker/Dockerfile, target: server, args: {BASE: "${JUMBO_BASE_IMAGE:-python:3.11-slim-bookworm}"}}
    command: ["jumbo", "router", "--listen", "tls/0.0.0.0:7447", "--dictionary", "/secrets/zenoh/users.txt",
              "--rig", "r1", "--tls-cert", "/secrets/tls/router.pem", "--tls-key", "/secrets/tls/router.key"]
    volumes:
      - ${JUMBO_SECRETS:-./secrets}/zenoh/users.txt:/secrets/zenoh/users.txt:ro
      - ${JUMBO_SECRETS:-./secrets}/tls/router.pem:/secrets/tls/router.pem:ro
      - ${JUMBO_SECRETS:-./secrets}/tls/router.key:/secrets/tls/router.key:ro
    cap_add: [SYS_NICE]  # the supervision heartbeats pass through it (controller/rt_priority.py)
    networks: [rig]
  server:
    image: localhost/jumbo-console:server
    build: {context: .., dockerfile: docker/Dockerfile, target: server, args: {BASE: "${JUMBO_BASE_IMAGE:-python:3.11-slim-bookworm}"}}
    environment:
      JUMBO_SECRET_KEY: ${JUMBO_SECRET_KEY:?set JUMBO_SECRET_KEY}
      JUMBO_ZENOH_MODE: client
      JUMBO_ZENOH_CONNECT: '["tls/router:7447"]'
      JUMBO_ZENOH_CREDENTIALS_FILE: /secrets/zenoh/console.cred
      JUMBO_ZENOH_TLS_CA: /secrets/tls/ca.pem
      JUMBO_COMMAND_KEY_FILE: /secrets/command.key
      JUMBO_RIG_IDS: '["r1"]'
      JUMBO_VIEWER: "true"
    ports: ["127.0.0.1:${JUMBO_HOST_PORT:-8000}:8000"]
    volumes:
      - server-data:/data
      - ${JUMBO_SECRETS:-./secrets}/zenoh/console.cred:/secrets/zenoh/console.cred:ro
      - ${JUMBO_SECRETS:-./secrets}/tls/ca.pem:/secrets/tls/ca.pem:ro
      - ${JUMBO_SECRETS:-./secrets}/command.key:/secrets/command.key:ro
    depends_on: [router]
    networks: [rig]
  hub:
    image: localhost/jumbo-console:sim
    build: {context: .., dockerfile: docker/Dockerfile, target: sim, args: {BASE: "${JUMBO_BASE_IMAGE:-python:3.11-slim-bookworm}"}}
    command: ["jumbo", "hub", "--host", "0.0.0.0", "--port", "54700"]
    cap_add: [SYS_NICE]  # the rig-side loops ask for SCHED_FIFO (controller/rt_priority.py)
    networks: [can]
  sim:
    image: localhost/jumbo-console:sim
    build: {context: .., dockerfile: docker/Dockerfile, target: sim, args: {BASE: "${JUMBO_BASE_IMAGE:-python:3.11-slim-bookworm}"}}
    command: ["jumbo", "sim", "plans/traelen.json", "--can-channel", "ws://hub:54700", "--face", "rough"]
    depends_on: [hub]
    cap_add: [SYS_NICE]
    networks: [can]
  controller:
    image: localhost/jumbo-console:controller
    build: {context: .., dockerfile: docker/Dockerfile, target: controller, args: {BASE: "${JUMBO_BASE_IMAGE:-python:3.11-slim-bookworm}"}}
    command: ["jumbo", "controller", "--rig-id", "r1", "--can-interface", "remote", "--can-channel", "ws://hub:54700",
              "--zenoh-mode", "client", "--connect", "tls/router:7447", "--tls-ca", "/secrets/tls/ca.pem",
              "--zenoh-credentials", "/secrets/zenoh/rig-r1.cred", "--command-key", "/secrets/rig-r1.key",
              "--journal", "/data/r1.journal",
              # the simulated link (a websocket hub between containers), as jumbo up gives it:
              # jumbo/processes.py SIM_LINK_*; a controller on a real rig's bus drops these three
              "--feedback-timeout", "0.25", "--link-jitter", "0.25", "--follow-persist", "0.05"]
    volumes:
      - controller-data:/data
      - ${JUMBO_SECRETS:-./secrets}/zenoh/rig-r1.cred:/secrets/zenoh/rig-r1.cred:ro
      - ${JUMBO_SECRETS:-./secrets}/tls/ca.pem:/secrets/tls/ca.pem:ro
      - ${JUMBO_SECRETS:-./secrets}/rig-r1.key:/secrets/rig-r1.key:ro  # its own key, never the server's master
    cap_add: [SYS_NICE]
    depends_on: [router, sim]
    networks: [rig, can]
networks:
  rig: {}
  can: {internal: true}
volumes:
  server-data: {}
  controller-data: {}
