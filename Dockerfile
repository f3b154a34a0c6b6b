# syntax=docker/dockerfile:1
# Fetchwise in one image: `fetchwise serve` by default; `worker` or `db upgrade`
# (or any `admin ...` command) by argument, e.g.
#   docker build -t fetchwise .
#   docker run --rm fetchwise db upgrade
#   docker run --rm -p 8000:8000 fetchwise            # serve
#   docker run --rm fetchwise worker --processes 1
# compose.yaml runs it with PostgreSQL and Redis (README.md, "Docker").

# ---- build: the project's wheel, and a wheel of every dependency ----------
FROM python:3.11.13-slim-bookworm AS build

ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
WORKDIR /src
# only what the wheel is made of (pyproject.toml's packages and package data)
COPY pyproject.toml README.md ./
COPY planner/ planner/
COPY app/ app/
# the build backend (setuptools, pinned in pyproject.toml) is installed in
# pip's isolated build environment; the dependencies are the versions
# pyproject.toml pins, as wheels (all of them have manylinux wheels: no
# compiler in this image)
RUN python -m pip wheel --no-deps --wheel-dir /wheels . \
 && python -m pip wheel --wheel-dir /wheels /wheels/fetchwise-*.whl

# ---- runtime: the wheel installed into a venv, run as a non-root user -----
FROM python:3.11.13-slim-bookworm AS runtime

ARG FETCHWISE_UID=10001
RUN groupadd --system --gid "${FETCHWISE_UID}" fetchwise \
 && useradd --system --uid "${FETCHWISE_UID}" --gid fetchwise --no-create-home \
            --home-dir /nonexistent --shell /usr/sbin/nologin fetchwise \
 && mkdir -p /data /app \
 && chown fetchwise:fetchwise /data /app

# one BLAS/OpenMP thread per process: the parallelism is the worker processes
# and the review's re-solve pool (architecture.md); with all three set,
# `fetchwise worker` does not need to restart itself to set them
ENV VIRTUAL_ENV=/opt/fetchwise \
    PATH=/opt/fetchwise/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    FETCHWISE_DATA_DIR=/data \
    FETCHWISE_HOST=0.0.0.0 \
    FETCHWISE_PORT=8000

# the wheels are bind-mounted from the build stage, so they are in no layer
# of this image; --no-index: nothing but those wheels is installed
RUN --mount=type=bind,from=build,source=/wheels,target=/wheels \
    python -m venv /opt/fetchwise \
 && /opt/fetchwise/bin/pip install --no-cache-dir --no-index --find-links=/wheels \
        /wheels/fetchwise-*.whl

WORKDIR /app
USER ${FETCHWISE_UID}:${FETCHWISE_UID}
# SQLite database and queue (when no URL is given), the generated secret key
VOLUME ["/data"]
EXPOSE 8000

# slim has no curl: the standard library asks /healthz (compose disables this
# check for the worker and migrate services, which serve no HTTP)
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('FETCHWISE_PORT', '8000') + '/healthz', timeout=4)"]

ENTRYPOINT ["fetchwise"]
CMD ["serve"]
