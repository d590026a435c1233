# granflow-server with podman-compose (or docker compose):
#   deploy/build-image.sh                       # the image localhost/granflow:latest
#   podman-compose -p granflow -f deploy/compose.yaml up -d
#   build-dp/client/granflow health             # SERVING, on 127.0.0.1:50051
# GRANFLOW_PORT picks another host port. Settings: docs/server.md, docs/deploy.md.
services:
  server:
    image: localhost/granflow:latest
    # Only on this machine's loopback; publish "50051:50051" to serve others.
    ports:
      - "127.0.0.1:${GRANFLOW_PORT:-50051}:50051"
    volumes:
      - granflow-data:/var/lib/granflow
    # The job limits match the CPUs given to the container: one job at a time
    # with 2 engine threads (without GRANFLOW_THREADS_PER_JOB the server counts
    # the host's cores).
    environment:
      GRANFLOW_LISTEN: "0.0.0.0:50051"
      GRANFLOW_DATA_DIR: /var/lib/granflow
      GRANFLOW_MAX_CONCURRENT: "1"
      GRANFLOW_THREADS_PER_JOB: "2"
      GRANFLOW_MAX_QUEUED: "100"
      GRANFLOW_MAX_GRAINS: "2000000"
      GRANFLOW_MAX_STEPS: "2000000000"
      GRANFLOW_MAX_OUTPUT_BYTES: "21474836480"
      GRANFLOW_SHUTDOWN_DEADLINE: "30"
      GRANFLOW_LOG_LEVEL: info
    cpus: 2
    mem_limit: 4g
    ulimits:
      nofile:
        soft: 16384
        hard: 16384
      nproc:
        soft: 8192
        hard: 8192
    # granflow health: the standard gRPC health service, exit 0 when SERVING.
    healthcheck:
      test: ["CMD", "/usr/local/bin/granflow", "--timeout", "3", "health", "--server", "127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s
    # SIGTERM: NOT_SERVING, running jobs checkpoint, exit within 30 s.
    stop_signal: SIGTERM
    stop_grace_period: 45s
    restart: unless-stopped
volumes:
  granflow-data: {}
