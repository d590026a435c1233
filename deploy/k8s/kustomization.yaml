# Render: kubectl kustomize deploy/k8s   (apply: kubectl apply -k deploy/k8s)
# Check offline: deploy/validate-manifests.sh
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - statefulset.yaml
  - service.yaml
# The server's settings (docs/server.md), as environment variables. The
# limits match the StatefulSet's resources: one job at a time
# (GRANFLOW_MAX_CONCURRENT=1) with as many threads as the CPU request (4);
# without GRANFLOW_THREADS_PER_JOB the server would count the node's cores,
# not the pod's share. The largest result must fit the volume (50Gi).
configMapGenerator:
  - name: granflow-server
    literals:
      - GRANFLOW_LISTEN=0.0.0.0:50051
      - GRANFLOW_DATA_DIR=/var/lib/granflow
      - GRANFLOW_MAX_CONCURRENT=1
      - GRANFLOW_THREADS_PER_JOB=4
      - GRANFLOW_MAX_QUEUED=100
      - GRANFLOW_MAX_GRAINS=2000000
      - GRANFLOW_MAX_STEPS=2000000000
      - GRANFLOW_MAX_OUTPUT_BYTES=21474836480
      - GRANFLOW_CHECKPOINT_INTERVAL=10
      - GRANFLOW_SHUTDOWN_DEADLINE=30
      - GRANFLOW_LOG_LEVEL=info
      # TLS and tokens from the Secrets the StatefulSet mounts (docs/deploy.md:
      # kubectl create secret tls granflow-server-tls ..., and generic
      # granflow-server-tokens --from-file=tokens=...); the kubelet's probes
      # ask the plaintext health-only port.
      - GRANFLOW_TLS_CERT=/etc/granflow/tls/tls.crt
      - GRANFLOW_TLS_KEY=/etc/granflow/tls/tls.key
      - GRANFLOW_TOKEN_FILE=/etc/granflow/tokens/tokens
      - GRANFLOW_HEALTH_LISTEN=0.0.0.0:8081
# Where the image comes from in your cluster (built by deploy/build-image.sh,
# pushed with `podman push` to a registry the cluster pulls from):
images:
  - name: localhost/granflow
    newName: localhost/granflow
    newTag: latest
