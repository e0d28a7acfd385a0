# The gamut deployment on one Docker host (DESIGN section 2): a Dask scheduler,
# N workers, the API, PostgreSQL (the catalog) and MinIO (the Zarr store, S3).
# Every long-running service has a health check and starts only once what it
# needs is healthy. deploy/README.md says how to run it and how to go beyond it.
#
#   GAMUT_API_KEY=... docker-compose up -d --build     the services
#   GAMUT_API_KEY=... docker-compose run --rm sweep    the small preset sweep
#
# Compose specification (no `version:` key); needs docker-compose >= 1.29 or
# `docker compose` v2. docker-compose 1.29 honours deploy.replicas and
# deploy.resources.limits.memory without --compatibility.

# One image for the scheduler, the workers, the API and the sweep driver.
x-gamut-image: &gamut-image
  image: ${GAMUT_IMAGE:-gamut:latest}
  build:
    context: .
    dockerfile: deploy/Dockerfile

# The addresses, written once and referred to below.
x-addresses:
  scheduler: &scheduler-address tcp://scheduler:8786
  db: &db-url postgresql+psycopg://gamut:gamut@postgres:5432/gamut
  store: &store-url s3://gamut/small.zarr
  s3-endpoint: &s3-endpoint http://minio:9000

# What every process that reads or writes the Zarr store needs (s3fs).
x-store-env: &store-env
  GAMUT_STORE: *store-url
  GAMUT_S3_ENDPOINT_URL: *s3-endpoint
  AWS_ACCESS_KEY_ID: ${GAMUT_S3_ACCESS_KEY:-gamut}
  AWS_SECRET_ACCESS_KEY: ${GAMUT_S3_SECRET_KEY:-gamut-minio-secret}
  AWS_DEFAULT_REGION: us-east-1

services:
  scheduler:
    <<: *gamut-image
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    environment:
      # no task queued behind a running one: a dying worker then takes no innocent task with it (workers/driver.py)
      DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION: "1.0"
    ports:
      - "127.0.0.1:${GAMUT_DASHBOARD_PORT:-8787}:8787"  # the Dask dashboard, on this host only
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://localhost:8787/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 10s
    restart: unless-stopped

  worker:
    <<: *gamut-image
    # One task at a time per worker (Dr.Jit parallelises inside it); memory
    # "auto" is the container's limit below. Scale with GAMUT_WORKERS or
    # `docker-compose up -d --scale worker=N`.
    command: ["dask", "worker", *scheduler-address, "--nthreads", "1", "--nworkers", "1",
              "--memory-limit", "auto", "--dashboard-address", ":8789"]
    environment:
      <<: *store-env
      # Dr.Jit threads per worker; unset = all cores of the container. With
      # several workers on one host, set it to cores / workers.
      GAMUT_RENDER_THREADS:
    deploy:
      replicas: ${GAMUT_WORKERS:-2}
      resources:
        limits:
          memory: ${GAMUT_WORKER_MEMORY:-8g}
    depends_on:
      scheduler:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://localhost:8789/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  api:
    <<: *gamut-image
    # migrate the catalog first (idempotent): the deployed API does not migrate on its own, and its health check
    # needs the tables
    # GAMUT_API_WORKERS processes (api.app.app_from_environment: settings from GAMUT_*, the gamut read at startup),
    # sharing the recipes volume, where uploads and print jobs live too
    command: ["sh", "-c", "python -m workers.catalog && exec uvicorn api.app:app_from_environment --factory --host 0.0.0.0 --port 8000 --workers ${GAMUT_API_WORKERS:-2}"]
    volumes:
      - recipes:/var/lib/gamut/recipes
    environment:
      <<: *store-env
      GAMUT_RECIPES_DIR: /var/lib/gamut/recipes
      GAMUT_DB_URL: *db-url
      GAMUT_ENVIRONMENT: deployed
      GAMUT_API_KEY: ${GAMUT_API_KEY:?set GAMUT_API_KEY to the API's secret key (the API refuses the placeholder)}
      # each of the GAMUT_API_WORKERS processes meters rate / processes of the rate limit
      GAMUT_PROCESSES: ${GAMUT_API_WORKERS:-2}
    ports:
      - "${GAMUT_API_PORT:-8000}:8000"
    depends_on:
      postgres:
        condition: service_healthy
      minio:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://localhost:8000/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  postgres:
    image: postgres:16
    environment:
      POSTGRES_DB: gamut
      POSTGRES_USER: gamut
      POSTGRES_PASSWORD: gamut
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-h", "127.0.0.1", "-U", "gamut", "-d", "gamut"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  # MinIO's community images are frozen at their last release and served from
  # quay.io (Docker Hub's minio/minio is gone); any S3-compatible store will do:
  # change GAMUT_S3_ENDPOINT_URL and the keys.
  minio:
    image: ${GAMUT_MINIO_IMAGE:-quay.io/minio/minio:RELEASE.2025-09-07T16-13-09Z}
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${GAMUT_S3_ACCESS_KEY:-gamut}
      MINIO_ROOT_PASSWORD: ${GAMUT_S3_SECRET_KEY:-gamut-minio-secret}
    ports:
      - "127.0.0.1:${GAMUT_MINIO_CONSOLE_PORT:-9001}:9001"  # the MinIO console, on this host only
    volumes:
      - minio-data:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  # One-shot: creates the bucket of GAMUT_STORE, then exits 0 (also when it exists).
  minio-init:
    image: ${GAMUT_MC_IMAGE:-quay.io/minio/mc:RELEASE.2025-08-13T08-35-41Z}
    environment:
      MC_HOST_store: http://${GAMUT_S3_ACCESS_KEY:-gamut}:${GAMUT_S3_SECRET_KEY:-gamut-minio-secret}@minio:9000
    command: ["mb", "--ignore-existing", "store/gamut"]
    depends_on:
      minio:
        condition: service_healthy
    restart: "no"

  # The job: `docker-compose run --rm sweep` runs the small preset; any other
  # `gamut sweep ...` command runs the same way (`... run --rm sweep gamut sweep list`).
  sweep:
    <<: *gamut-image
    profiles: ["sweep"]
    command: ["gamut", "sweep", "run", "--preset", "small",
              "--scheduler", *scheduler-address, "--store", *store-url, "--db", *db-url]
    environment:
      <<: *store-env
      GAMUT_DB_URL: *db-url
      DASK_SCHEDULER_ADDRESS: *scheduler-address
    depends_on:
      scheduler:
        condition: service_healthy
      worker:
        condition: service_healthy
      postgres:
        condition: service_healthy
      minio-init:
        condition: service_completed_successfully
    restart: "no"

volumes:
  postgres-data:
  minio-data:
  recipes:
