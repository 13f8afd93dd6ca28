# docker compose -f docker/compose.yaml up --build
# The API migrates the shared SQLite database on start; the worker waits for it.
services:
  api:
    build: {context: .., dockerfile: docker/Dockerfile}
    ports: ["8000:8000"]
    volumes: [demcal-data:/data]
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')"]
      interval: 5s
      retries: 20
  worker:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["demcal-worker"]
    environment:
      DEMCAL_MAX_PARALLEL_SIMULATIONS: "3"
    volumes: [demcal-data:/data]
    depends_on:
      api: {condition: service_healthy}
volumes:
  demcal-data:
