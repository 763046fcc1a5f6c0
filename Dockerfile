# biaxdem service: the run queue, the REST API and the page on port 8000.
#
#   docker build -t biaxdem .
#   docker run -p 8000:8000 -v biaxdem-data:/data \
#     -e BIAXDEM_TOKEN="$(python3 -c 'import secrets; print(secrets.token_urlsafe(32))')" \
#     -e BIAXDEM_TRUSTED_HOSTS=localhost,127.0.0.1 biaxdem
#
# Bound to 0.0.0.0 inside the container, so writes need the token: the server
# refuses to start without a good BIAXDEM_TOKEN (printable ASCII, at least 16
# characters, at least 10 different ones).  BIAXDEM_TRUSTED_HOSTS names the
# Host headers the service answers (add the name it is reached by); without it
# an off-loopback server answers IP addresses and localhost only.  For public
# exposure put a reverse proxy with TLS and timeouts in front of it.
#
# Two stages: the kernel is compiled in the first, the final image has no
# compiler.  Install steps as in .ci/run: a virtual environment, pip upgraded,
# `pip install .`.  The base image is pinned by its digest (python
# 3.11.13-slim-bookworm, the multi-platform index), the Debian packages by
# their bookworm versions; to move them, change the digest and the versions
# together (`apt-cache policy tini build-essential` in the new base).

# -- build: compile the kernel and install the package into /opt/venv ------------------
FROM python:3.11.13-slim-bookworm@sha256:86adf8dbadc3d6e82ee5dd2c74bec2e1c2467cdad47886280501df722372d2e1 AS build

ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential=12.9 \
    && rm -rf /var/lib/apt/lists/*

# The kernel is compiled for the build machine's CPU (-march=native, as in
# .ci/run), profile-guided (setup.py: a short training run between two
# compilations; BIAXDEM_PGO=0 skips it).  For an image that must run on other CPUs:
#   docker build --build-arg BIAXDEM_MARCH=x86-64-v2 -t biaxdem .
ARG BIAXDEM_MARCH=native

WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY solver/ solver/
COPY service/ service/
COPY static/ static/
# build the kernel from its source here, never from a host's compiled leftovers
RUN find solver -name '*.so' -delete \
    && python3 -m venv /opt/venv \
    && /opt/venv/bin/python -m pip install --upgrade pip \
    && BIAXDEM_MARCH="$BIAXDEM_MARCH" /opt/venv/bin/pip install .

# -- run: the virtual environment, tini, an unprivileged user ----------------------------
FROM python:3.11.13-slim-bookworm@sha256:86adf8dbadc3d6e82ee5dd2c74bec2e1c2467cdad47886280501df722372d2e1 AS run

ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1

RUN apt-get update \
    && apt-get install -y --no-install-recommends tini=0.19.0-1+b3 \
    && rm -rf /var/lib/apt/lists/*

COPY --from=build /opt/venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH \
    BIAXDEM_DATA_DIR=/data

RUN useradd --create-home --uid 1000 biaxdem \
    && mkdir -p /data \
    && chown biaxdem:biaxdem /data
USER 1000
WORKDIR /home/biaxdem
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/livez', timeout=4)"

# tini is PID 1: it forwards signals to the server and reaps every orphan
# (the dispatcher also reaps the ensemble workers it orphans, for servers that
# run as PID 1 or as a subreaper without an init)
ENTRYPOINT ["/usr/bin/tini", "--"]
# BIAXDEM_TOKEN comes from `docker run -e` (never baked into the image)
CMD ["biaxdem", "serve", "--host", "0.0.0.0", "--port", "8000"]
