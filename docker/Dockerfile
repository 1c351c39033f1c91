# Runtime image of the packing service: the runtime dependencies only (no torch, no training extra),
# a non-root user, a health check on /livez. Build from the repository root:
#   docker build -f docker/Dockerfile -t packing-service .
# (docker/compose.yaml does this and adds PostgreSQL.)

FROM python:3.11-slim AS build
# npm, for the build only: service/static/vendor.sh fetches three.js, Swagger UI and ReDoc from the npm
# registry (versions and sha512 pinned in service/static/vendor.lock) into the package's static files
RUN apt-get update \
    && apt-get install -y --no-install-recommends npm \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml README.md ./
COPY service ./service
COPY training ./training
RUN bash service/static/vendor.sh
# wheels of the project and of its runtime dependencies; `pip wheel .` installs no extras
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PACKING_HOST=0.0.0.0 \
    PACKING_PORT=8000 \
    PACKING_DATABASE_URL=sqlite:////data/packing.db \
    PACKING_MODELS_DIR=/app/models \
    NUMBA_CACHE_DIR=/home/packing/.cache/numba
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin packing \
    && mkdir -p /data /app \
    && chown packing:packing /data
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir --no-index /wheels/*.whl && rm -rf /wheels
COPY models /app/models
USER packing
WORKDIR /app
# compile the numba kernels once at build time, into the user's cache, so a start is fast
RUN python -c "from service.engine import warm_up; warm_up(); from service import planning; planning.warm_up()"
EXPOSE 8000
VOLUME ["/data"]
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/livez' % os.environ.get('PACKING_PORT', '8000'), timeout=2)"
CMD ["packing-service"]
