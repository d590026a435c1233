# The gRPC port for clients: granflow --server granflow-server.NAMESPACE:50051
apiVersion: v1
kind: Service
metadata:
  name: granflow-server
  labels:
    app.kubernetes.io/name: granflow-server
    app.kubernetes.io/part-of: granflow
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: granflow-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
---
# The StatefulSet's governing (headless) Service: a stable DNS name for the pod.
apiVersion: v1
kind: Service
metadata:
  name: granflow-server-headless
  labels:
    app.kubernetes.io/name: granflow-server
    app.kubernetes.io/part-of: granflow
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: granflow-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
