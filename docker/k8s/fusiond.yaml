# fusiond on Kubernetes: API nodes and GPU worker nodes sharing one PostgreSQL (records, job
# queue, leases) and one ReadWriteMany volume (frames, meshes). See README.md in this folder.
#   kubectl create secret generic fusiond-store \
#     --from-literal=url='postgresql://fusiond:PASSWORD@my-postgres.example:5432/fusiond?sslmode=require'
#   kubectl apply -f docker/k8s/fusiond.yaml
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: fusiond-blobs
spec:
  accessModes: [ReadWriteMany]          # NFS, CephFS, EFS, Filestore, Azure Files ...
  resources:
    requests:
      storage: 200Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fusiond-api
spec:
  replicas: 2
  selector:
    matchLabels: {app: fusiond, role: api}
  template:
    metadata:
      labels: {app: fusiond, role: api}
    spec:
      containers:
        - name: fusiond
          image: fusiond:latest        # docker build -f docker/Dockerfile -t fusiond .
          args: ["--store", "$(FUSIOND_STORE)", "--blobs", "/blobs", "--role", "api"]
          env:
            - name: FUSIOND_STORE
              valueFrom: {secretKeyRef: {name: fusiond-store, key: url}}
          ports: [{containerPort: 8080, name: http}]
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 2Gi}      # --max-body-memory-mb bounds bodies held at once
          volumeMounts:
            - {name: blobs, mountPath: /blobs}
      volumes:
        - name: blobs
          persistentVolumeClaim: {claimName: fusiond-blobs}
---
apiVersion: v1
kind: Service
metadata:
  name: fusiond
spec:
  selector: {app: fusiond, role: api}
  ports: [{port: 80, targetPort: http, name: http}]
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fusiond-worker
spec:
  replicas: 1                          # the ScaledObject below sets it from the queue
  selector:
    matchLabels: {app: fusiond, role: worker}
  template:
    metadata:
      labels: {app: fusiond, role: worker}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
    spec:
      terminationGracePeriodSeconds: 60  # SIGTERM requeues the running job; a kill waits --lease-s
      containers:
        - name: fusiond
          image: fusiond:latest
          args: ["--store", "$(FUSIOND_STORE)", "--blobs", "/blobs", "--role", "worker",
                 "--lease-s", "30", "--workers", "1"]
          env:
            - name: FUSIOND_STORE
              valueFrom: {secretKeyRef: {name: fusiond-store, key: url}}
            - name: NVIDIA_DRIVER_CAPABILITIES
              value: compute,utility,graphics   # the NVIDIA Vulkan ICD is mounted only with graphics
          ports: [{containerPort: 8080, name: http}]
          readinessProbe:
            httpGet: {path: /readyz, port: http}   # 503 without a Vulkan device or the store
            periodSeconds: 10
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
          resources:
            limits:
              nvidia.com/gpu: 1        # remove on CPU-only nodes: lavapipe runs the same jobs, slower
              memory: 8Gi
          volumeMounts:
            - {name: blobs, mountPath: /blobs}
      volumes:
        - name: blobs
          persistentVolumeClaim: {claimName: fusiond-blobs}
---
# KEDA: one worker per queued or running job, 0..8, read straight from the record store.
# (Without KEDA: an HPA on the fusiond_queue_depth metric through prometheus-adapter.)
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: fusiond-worker
spec:
  scaleTargetRef: {name: fusiond-worker}
  minReplicaCount: 0
  maxReplicaCount: 8
  cooldownPeriod: 300
  triggers:
    - type: postgresql
      metadata:
        connectionFromEnv: FUSIOND_STORE
        query: "SELECT COUNT(*) FROM records WHERE state IN ('queued', 'running')"
        targetQueryValue: "1"
