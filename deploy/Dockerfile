# One image for every service: `docker build -f deploy/Dockerfile .` (context: the repository root).
# The base image is a build argument (no Docker Hub here: see deploy/make-base-image.sh); it needs
# python3 (>= 3.11) with venv and pip, and CA certificates so pip reaches the index.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

# extras of uwb-follow to install (the viewer is about 500 MB; a drone image can leave it out; report
# (matplotlib) is what `uwbf sim` writes its run folder with; mocap (qtm-rt) the device-level simulation needs)
ARG EXTRAS=viewer,record,report,mocap
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/uwbf \
    PATH=/opt/uwbf/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

RUN python3 -m venv /opt/uwbf

# dependencies first (a layer that survives code changes): install the project's requirements from a stub
WORKDIR /src
COPY pyproject.toml README.md ./
RUN mkdir -p schemas services sim && touch schemas/__init__.py services/__init__.py sim/__init__.py \
    && pip install ".[${EXTRAS}]" \
    && pip uninstall -y uwb-follow \
    && rm -rf schemas services sim build *.egg-info

# the project itself
COPY schemas schemas
COPY services services
COPY sim sim
RUN pip install --no-deps . && rm -rf build *.egg-info \
    && (rerun analytics disable >/dev/null 2>&1 || true)
COPY deploy/healthcheck.py /usr/local/bin/uwbf-healthcheck
COPY deploy/zenoh/compose-client.json5 /etc/uwbf/zenoh/compose-client.json5
RUN sed -i '1s|.*|#!/opt/uwbf/bin/python|' /usr/local/bin/uwbf-healthcheck && chmod 755 /usr/local/bin/uwbf-healthcheck \
    && uwbf --help >/dev/null && uwbf-healthcheck --help >/dev/null

WORKDIR /data
# exec form: uwbf is the process that receives SIGTERM from `docker stop` / `docker compose down`
ENTRYPOINT ["uwbf"]
CMD ["--help"]
