# granflow-server with podman-compose (or docker compose):
#   deploy/build-image.sh                       # the image localhost/granflow:latest
#   deploy/make-secrets.sh                      # deploy/secrets/: TLS files, a token
#   podman-compose -p granflow -f deploy/compose.yaml up -d
#   build-dp/client/granflow --tls-ca deploy/secrets/tls/ca.crt \
#     --token-file deploy/secrets/admin.token list     # TLS on 127.0.0.1:50051
# GRANFLOW_PORT picks another host port. Settings: docs/server.md, docs/deploy.md.
services:
  server:
    image: localhost/granflow:latest
    # Only on this machine's loopback; publish "50051:50051" to serve others.
    ports:
      - "127.0.0.1:${GRANFLOW_PORT:-50051}:50051"
    volumes:
      - granflow-data:/var/lib/granflow
      # The server's TLS certificate and key, and the token file (hashed
      # tokens), from deploy/make-secrets.sh; read-only.
      - ./secrets/tls:/etc/granflow/tls:ro
      - ./secrets/tokens:/etc/granflow/tokens:ro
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
      GRANFLOW_TLS_CERT: /etc/granflow/tls/tls.crt
      GRANFLOW_TLS_KEY: /etc/granflow/tls/tls.key
      GRANFLOW_TOKEN_FILE: /etc/granflow/tokens/tokens
      # The health check below asks this plaintext, health-only port.
      GRANFLOW_HEALTH_LISTEN: 127.0.0.1:8081
    cpus: 2
    mem_limit: 4g
    ulimits:
      nofile:
        soft: 16384
        hard: 16384
      nproc:
        soft: 8192
        hard: 8192
    # granflow health: the standard gRPC health service, exit 0 when SERVING
    # (the health-only port: plaintext, no token).
    healthcheck:
      test: ["CMD", "/usr/local/bin/granflow", "--timeout", "3", "health", "--server", "127.0.0.1:8081"]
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
