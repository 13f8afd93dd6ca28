# demcal on Debian 12: Yade 2023.02a and PostgreSQL 15 from Debian's packages, demcal in /venv.
# One image for every service of docker/compose.yaml (api, worker, the Dask scheduler and workers, postgres).
#
# Build it with scripts/docker_build.sh, which makes the base image and the wheelhouse first:
#   BASE      demcal-base:bookworm, debootstrap'd from this machine's Debian mirror (scripts/docker_base_image.sh);
#             its apt sources are that mirror's, the only network this build uses.
#   wheels    var/wheelhouse/, filled by the host's pip: pip here runs with --no-index, so the build needs no
#             package index and no certificate, and the same wheelhouse gives the same Python packages.
ARG BASE=demcal-base:bookworm
FROM ${BASE} AS system

# yade (its Python module runs in Debian's /usr/bin/python3); python3-venv for demcal's own interpreter;
# postgresql-15 for the compose file's database (no cluster is made at install: the postgres service makes its
# own in its volume); util-linux's setpriv for each Yade process's parent-death signal.
RUN mkdir -p /etc/postgresql-common/createcluster.d \
 && echo 'create_main_cluster = false' >/etc/postgresql-common/createcluster.d/no-main-cluster.conf \
 && apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      yade python3-venv postgresql-15 util-linux ca-certificates \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb \
 && /usr/bin/python3 -c "import sys; sys.path.insert(0, '/usr/lib/x86_64-linux-gnu/yade-double/py'); import yade"

# Python packages, in a stage of their own (the wheels and the sources stay out of the final image): the pinned
# wheels first (a layer that changes only with the wheelhouse), then demcal itself (non-editable), with no index.
FROM system AS python
COPY var/wheelhouse /wheels
RUN python3 -m venv /venv \
 && /venv/bin/pip install --no-cache-dir --no-index --find-links /wheels -r /wheels/requirements.txt
WORKDIR /src
COPY pyproject.toml README.md ./
COPY cli cli
COPY demcal demcal
COPY storage storage
COPY service service
COPY worker worker
COPY migrations migrations
COPY yade_scripts yade_scripts
RUN /venv/bin/pip install --no-cache-dir --no-index --no-deps --no-build-isolation .

FROM system
COPY --from=python /venv /venv
RUN /venv/bin/python -c "import demcal.service.main, demcal.worker.dask_simulator, demcal.storage.database, importlib.util as u; assert u.find_spec('service') is None" \
 && /venv/bin/demcal-admin --help >/dev/null
COPY docker/postgres-entrypoint.sh /usr/local/bin/demcal-postgres
# demcal's processes run as an unprivileged user; its simulations and packings live in /data.
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin demcal \
 && mkdir -p /data/work /data/packings /var/lib/postgresql/data /run/postgresql \
 && chown -R demcal:demcal /data \
 && chown -R postgres:postgres /var/lib/postgresql /run/postgresql && chmod 700 /var/lib/postgresql/data
USER demcal
WORKDIR /data
ENV PATH=/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    DEMCAL_WORK_DIR=/data/work \
    DEMCAL_PACKING_CACHE_DIR=/data/packings \
    DEMCAL_YADE_PYTHON=/usr/bin/python3
EXPOSE 8000
CMD ["demcal-api", "--host", "0.0.0.0", "--port", "8000"]
