# demcal on Docker: PostgreSQL, the API, a worker whose simulations are tasks of a Dask cluster (a scheduler and
# two Dask workers, each running Yade in its own container). Every service runs the one image that
# scripts/docker_build.sh makes (demcal:latest; DEMCAL_IMAGE overrides it).
#
#   bash scripts/docker_build.sh
#   docker-compose -f docker/compose.yaml up -d          # or: docker compose -f docker/compose.yaml up -d
#   docker-compose -f docker/compose.yaml exec api demcal-admin create-key --team NAME
#   curl http://127.0.0.1:8000/health
#
# Networks: every service is on `backend`, an internal network (no route out of it: the containers reach each
# other and nothing else); the API alone is on `front` too, whose only use is its port, published on the host's
# loopback (127.0.0.1:${DEMCAL_PORT:-8000}) and nowhere else. No other port is published.
x-demcal: &demcal
  image: ${DEMCAL_IMAGE:-demcal:latest}
  networks: [backend]
  restart: on-failure
  environment:
    DEMCAL_DATABASE_URL: postgresql+psycopg://demcal:${DEMCAL_POSTGRES_PASSWORD:-demcal}@postgres:5432/demcal
    DEMCAL_DASK_SCHEDULER: tcp://dask-scheduler:8786

services:
  postgres:
    image: ${DEMCAL_IMAGE:-demcal:latest}
    networks: [backend]
    restart: on-failure
    user: postgres
    command: [demcal-postgres]
    environment:
      POSTGRES_PASSWORD: ${DEMCAL_POSTGRES_PASSWORD:-demcal}
    volumes: [postgres-data:/var/lib/postgresql/data]
    healthcheck:
      test: [CMD, /usr/lib/postgresql/15/bin/pg_isready, --host=127.0.0.1, --username=demcal, --dbname=demcal]
      interval: 2s
      timeout: 5s
      retries: 60

  api:
    <<: *demcal
    networks: [backend, front]
    # Migrates the database, then serves; only this service runs migrations.
    command: [sh, -c, "demcal-admin upgrade && exec demcal-api --host 0.0.0.0 --port 8000"]
    ports: ["127.0.0.1:${DEMCAL_PORT:-8000}:8000"]
    depends_on:
      postgres: {condition: service_healthy}
    healthcheck:
      test: [CMD, python, -c, "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=5)"]
      interval: 2s
      timeout: 10s
      retries: 90

  worker:
    <<: *demcal
    command: [demcal-worker]
    # The schema is the API's to migrate; the scheduler must answer before the worker starts (it exits naming the
    # address otherwise, and restarts).
    depends_on:
      api: {condition: service_healthy}
      dask-scheduler: {condition: service_healthy}

  dask-scheduler:
    <<: *demcal
    command: [dask, scheduler, --host, 0.0.0.0, --port, "8786", --no-dashboard]
    healthcheck:
      test: [CMD, python, -c, "import socket; socket.create_connection(('127.0.0.1', 8786), timeout=5).close()"]
      interval: 2s
      timeout: 10s
      retries: 60

  # The Dask workers run each simulation with their own DEMCAL_* settings (work and packing folders in /data).
  dask-worker-1:
    <<: *demcal
    command: [dask, worker, "tcp://dask-scheduler:8786", --nthreads, "1", --name, dask-worker-1, --no-dashboard]
    depends_on:
      dask-scheduler: {condition: service_healthy}

  dask-worker-2:
    <<: *demcal
    command: [dask, worker, "tcp://dask-scheduler:8786", --nthreads, "1", --name, dask-worker-2, --no-dashboard]
    depends_on:
      dask-scheduler: {condition: service_healthy}

networks:
  backend:
    internal: true
  front: {}

volumes:
  postgres-data:
