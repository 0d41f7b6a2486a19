# A five-agent swarm plus the data generator, one container each, on one bridge network
# (multicast discovery; UDP between containers). Start from the repository root:
#   docker compose -f docker/compose.yaml up --build
# Results and JSON logs: the fdpe-results volume; `docker compose logs -f` shows the logs.
# Not exercised by CI (no Docker engine on the CI machines); see docker/README.md.
x-agent: &agent
  image: fdpe
  build: {context: .., dockerfile: docker/Dockerfile}
  volumes: ["fdpe-results:/var/lib/fdpe", "./swarm-5.yaml:/etc/fdpe/swarm.yaml:ro"]
  restart: on-failure
  stop_signal: SIGTERM
  networks: [swarm]

services:
  datagen:
    <<: *agent
    entrypoint: ["fdpe-datagen", "--config", "/etc/fdpe/swarm.yaml"]
  agent-0: {<<: *agent, command: ["--config", "/etc/fdpe/swarm.yaml", "--id", "0"]}
  agent-1: {<<: *agent, command: ["--config", "/etc/fdpe/swarm.yaml", "--id", "1"]}
  agent-2: {<<: *agent, command: ["--config", "/etc/fdpe/swarm.yaml", "--id", "2"]}
  agent-3: {<<: *agent, command: ["--config", "/etc/fdpe/swarm.yaml", "--id", "3"]}
  agent-4: {<<: *agent, command: ["--config", "/etc/fdpe/swarm.yaml", "--id", "4"]}

networks:
  swarm: {}
volumes:
  fdpe-results: {}
