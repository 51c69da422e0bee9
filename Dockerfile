# The dashboard as `make run` serves it, on port 8000. Kept in step with the Makefile:
# the same lock file for Python, `npm ci` + `npm run build` for the frontend.
# Build: docker build -t ev3slam .   Run: docker run -p 8000:8000 -v ev3slam-data:/data ev3slam

FROM node:20.20-bookworm-slim AS frontend
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund --loglevel=error
COPY frontend/ ./
RUN npm run build

FROM python:3.11.7-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
COPY requirements.lock ./
RUN pip install -r requirements.lock
COPY pyproject.toml README.md ./
COPY backend/ backend/
COPY sim_worlds/ sim_worlds/
COPY --from=frontend /src/frontend/dist frontend/dist
RUN pip install --no-deps -e . \
    && useradd --system --create-home --uid 10001 ev3slam \
    && mkdir /data && chown ev3slam /data
USER ev3slam
# The SLAM engine's numba kernels, compiled once here into a cache the server's user can write
# (the source tree is root's); without it every new container would compile them again.
ENV NUMBA_CACHE_DIR=/home/ev3slam/.cache/numba
RUN python -m backend.slam.kernels
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=3s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2)"
# Inside a container the dashboard must listen on all interfaces to be reachable through -p.
CMD ["python", "-m", "backend", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
