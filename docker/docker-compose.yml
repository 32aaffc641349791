# docker compose -f docker/docker-compose.yml up -d          fusiond on lavapipe (CPU)
# docker compose -f docker/docker-compose.yml --profile nvidia up -d fusiond-nvidia
#                                                           the same on an NVIDIA GPU
# docker compose -f docker/docker-compose.yml --profile multinode up -d
#                                                           PostgreSQL, one api node, two workers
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

  # --- multinode: records in PostgreSQL, blobs on one shared volume, roles split ---------------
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

  fusiond-api:
    profiles: [multinode]
    image: fusiond
    command: ["--store", "postgresql://fusiond:fusiond@postgres:5432/fusiond",
              "--blobs", "/blobs", "--role", "api"]
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - fusiond-blobs:/blobs
    depends_on:
      postgres: {condition: service_healthy}
    restart: unless-stopped

  fusiond-worker:
    profiles: [multinode]
    image: fusiond
    command: ["--store", "postgresql://fusiond:fusiond@postgres:5432/fusiond",
              "--blobs", "/blobs", "--role", "worker", "--lease-s", "30"]
    deploy:
      replicas: 2
    volumes:
      - fusiond-blobs:/blobs
    depends_on:
      postgres: {condition: service_healthy}
    restart: unless-stopped
    stop_grace_period: 30s   # SIGTERM puts the running job back in the queue

volumes:
  fusiond-data:
  fusiond-pg:
  fusiond-blobs:
