# docker compose -f docker/docker-compose.yml up -d          fusiond on lavapipe (CPU)
# docker compose -f docker/docker-compose.yml --profile nvidia up -d fusiond-nvidia
#                                                           the same on an NVIDIA GPU
# docker compose -f docker/docker-compose.yml --profile multinode up -d
#                                                           PostgreSQL, MinIO, one api node,
#                                                           two workers
# The dashboard is then at http://127.0.0.1:8080/ (published on loopback only).
services:
  fusiond:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fusiond
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - fusiond-data:/data
    # A Kinect v1 on USB: pass the bus (the host's udev rule still decides the permissions,
    # server/ingest/kinect/README.md). Remove these two lines on machines without USB.
    devices:
      - /dev/bus/usb:/dev/bus/usb
    restart: unless-stopped
    stop_grace_period: 30s   # SIGTERM puts running jobs back in the queue

  fusiond-nvidia:
    profiles: [nvidia]
    image: fusiond
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - fusiond-data:/data
    environment:
      NVIDIA_DRIVER_CAPABILITIES: compute,utility,graphics
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu, compute, utility, graphics]
    restart: unless-stopped
    stop_grace_period: 30s

  # --- multinode: records in PostgreSQL, blobs in MinIO (S3), roles split --------------------
  # For a shared directory instead of S3 (NFS, a ReadWriteMany volume): --blobs /blobs with one
  # volume mounted at /blobs on every fusiond service, and no minio services.
  postgres:
    profiles: [multinode]
    image: postgres:15
    environment:
      POSTGRES_USER: fusiond
      POSTGRES_PASSWORD: fusiond   # change it; or point --store at a managed PostgreSQL
      POSTGRES_DB: fusiond
    volumes:
      - fusiond-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "fusiond"]
      interval: 2s
      retries: 30
    restart: unless-stopped

  minio:
    profiles: [multinode]
    image: minio/minio
    command: ["server", "/data", "--console-address", ":9001"]
    environment: &minio-keys
      MINIO_ROOT_USER: fusiond          # change both; or point --s3-endpoint at AWS S3 / Ceph RGW
      MINIO_ROOT_PASSWORD: fusiond-secret
    volumes:
      - fusiond-minio:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 2s
      retries: 30
    restart: unless-stopped

  # fusiond refuses to start on a missing bucket (a HEAD at start-up): make it once.
  minio-bucket:
    profiles: [multinode]
    image: minio/mc
    environment: *minio-keys
    entrypoint: ["sh", "-c", "mc alias set local http://minio:9000 \"$$MINIO_ROOT_USER\" \"$$MINIO_ROOT_PASSWORD\" && mc mb --ignore-existing local/fusiond"]
    depends_on:
      minio: {condition: service_healthy}

  fusiond-api:
    profiles: [multinode]
    image: fusiond
    command: ["--store", "postgresql://fusiond:fusiond@postgres:5432/fusiond",
              "--blobs", "s3://fusiond/blobs", "--s3-endpoint", "http://minio:9000",
              "--role", "api"]
    environment: &s3-keys   # what --s3-access-key/--s3-secret-key default to
      AWS_ACCESS_KEY_ID: fusiond
      AWS_SECRET_ACCESS_KEY: fusiond-secret
      AWS_REGION: us-east-1
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      postgres: {condition: service_healthy}
      minio-bucket: {condition: service_completed_successfully}
    restart: unless-stopped

  fusiond-worker:
    profiles: [multinode]
    image: fusiond
    command: ["--store", "postgresql://fusiond:fusiond@postgres:5432/fusiond",
              "--blobs", "s3://fusiond/blobs", "--s3-endpoint", "http://minio:9000",
              "--role", "worker", "--lease-s", "30"]
    environment: *s3-keys
    deploy:
      replicas: 2
    depends_on:
      postgres: {condition: service_healthy}
      minio-bucket: {condition: service_completed_successfully}
    restart: unless-stopped
    stop_grace_period: 30s   # SIGTERM puts the running job back in the queue

volumes:
  fusiond-data:
  fusiond-pg:
  fusiond-minio:
