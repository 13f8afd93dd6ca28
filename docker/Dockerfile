# demcal on Debian 12 with Yade 2023.02a from Debian's packages.
FROM debian:12-slim
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends yade python3-venv python3-pip \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY cli cli
COPY demcal demcal
COPY storage storage
COPY service service
COPY worker worker
COPY migrations migrations
COPY yade_scripts yade_scripts
RUN python3 -m venv /venv && /venv/bin/pip install --no-cache-dir -e .
ENV PATH=/venv/bin:$PATH \
    DEMCAL_DATABASE_URL=sqlite:////data/demcal.db \
    DEMCAL_WORK_DIR=/data/work \
    DEMCAL_PACKING_CACHE_DIR=/data/packings
VOLUME /data
EXPOSE 8000
CMD ["sh", "-c", "demcal-admin upgrade && demcal-api --host 0.0.0.0 --port 8000"]
