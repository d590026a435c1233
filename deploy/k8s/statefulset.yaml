# granflow-server as a one-replica StatefulSet: the job journal (SQLite) and
# the job directories live on a PersistentVolume made from the claim template,
# so a rescheduled pod finds every job and result again. One replica: the
# journal is one server's (the server is not a cluster of its own).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: granflow-server
  labels:
    app.kubernetes.io/name: granflow-server
    app.kubernetes.io/part-of: granflow
spec:
  serviceName: granflow-server-headless
  replicas: 1
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: granflow-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: granflow-server
        app.kubernetes.io/part-of: granflow
    spec:
      # SIGTERM: the server reports NOT_SERVING, checkpoints its running jobs
      # and exits within GRANFLOW_SHUTDOWN_DEADLINE (30 s); leave it more.
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      # No NAME_SERVICE_HOST, NAME_PORT... variables: for the Service
      # granflow-server they would be GRANFLOW_SERVER_*, beside the settings.
      enableServiceLinks: false
      containers:
        - name: server
          image: localhost/granflow:latest
          imagePullPolicy: IfNotPresent
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            # grpc.health.v1 only, plaintext and without tokens: for the probes.
            - name: health
              containerPort: 8081
              protocol: TCP
          # Settings: docs/server.md (flags and variables), docs/deploy.md.
          # The job limits match the resources below: one job at a time with
          # as many engine threads as the pod's CPU request.
          envFrom:
            - configMapRef:
                name: granflow-server
          resources:
            requests:
              cpu: "4"
              memory: 8Gi
            limits:
              cpu: "4"
              memory: 8Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/granflow
            - name: tmp
              mountPath: /tmp
            - name: tls
              mountPath: /etc/granflow/tls
              readOnly: true
            - name: tokens
              mountPath: /etc/granflow/tokens
              readOnly: true
          # Kubernetes' own gRPC probe (grpc.health.v1.Health/Check, service
          # ""), the same check as `granflow health`, on the plaintext
          # health-only port: the kubelet's probe cannot speak TLS.
          startupProbe:
            grpc:
              port: 8081
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 8081
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 1
          livenessProbe:
            grpc:
              port: 8081
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
        # The server's certificate and key (a kubernetes.io/tls Secret), and
        # the token file (tokens hashed: granflow-server make-token). The
        # server rereads the token file on SIGHUP:
        #   kubectl exec granflow-server-0 -- kill -HUP 1
        - name: tls
          secret:
            secretName: granflow-server-tls
            defaultMode: 0440
        - name: tokens
          secret:
            secretName: granflow-server-tokens
            defaultMode: 0440
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 50Gi
