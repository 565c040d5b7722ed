# Replicas of the stateless linkavoid service. Clients balance across them themselves: the
# headless Service gives one DNS A record per ready pod (linkavoid.<namespace>.svc), e.g.
#   linkavoid.Client(["10.0.0.11:50051", "10.0.0.12:50051", ...]) from a lookup of that name,
#   or a gRPC client with the dns:/// resolver and round_robin.
#
#   kubectl apply -f deploy/kubernetes/linkavoid.yaml
apiVersion: apps/v1
kind: Deployment
metadata:
  name: linkavoid
  labels: {app: linkavoid}
spec:
  replicas: 3
  selector:
    matchLabels: {app: linkavoid}
  template:
    metadata:
      labels: {app: linkavoid}
    spec:
      # The server stops within its shutdown grace (5 s): streams end with UNAVAILABLE, which
      # clients answer by going to another replica.
      terminationGracePeriodSeconds: 10
      securityContext:
        runAsNonRoot: true
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: linkavoid-server
          image: linkavoid-server:latest
          args: ["--shutdown-grace", "5"]
          # As the image sets it (deploy/Dockerfile): freed memory goes back to the system.
          env:
            - {name: MIMALLOC_PURGE_DELAY, value: "0"}
          ports:
            - {name: grpc, containerPort: 50051}
          # Kubernetes' built-in gRPC probes speak the standard health service directly.
          readinessProbe:
            grpc: {port: 50051, service: linkavoid.v1.LinkAvoidance}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051}
            initialDelaySeconds: 5
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: "1", memory: 64Mi}
            limits: {memory: 512Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
---
# Headless: no virtual IP, DNS answers with every ready pod, so each client spreads its calls
# over all replicas (a virtual IP would pin each HTTP/2 connection to one pod).
apiVersion: v1
kind: Service
metadata:
  name: linkavoid
  labels: {app: linkavoid}
spec:
  clusterIP: None
  selector: {app: linkavoid}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
