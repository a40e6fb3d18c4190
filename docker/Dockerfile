# Stopy service image: `docker build -f docker/Dockerfile -t stopy .` from the repository root.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    STOPY_LIBRARY_DIR=/data/libraries \
    STOPY_CACHE_DIR=/data/cache \
    STOPY_COURSES_DIR=/app/examples

RUN useradd --create-home --uid 10001 stopy \
    && mkdir -p /data/libraries /data/cache \
    && chown -R stopy:stopy /data

WORKDIR /app
COPY pyproject.toml README.md ./
COPY engine ./engine
COPY service ./service
COPY examples ./examples
RUN pip install . && rm -rf /app/build

USER stopy
WORKDIR /home/stopy
VOLUME ["/data"]
EXPOSE 8000

# The built-in library is built on first start (then cached in /data/cache): allow for that.
HEALTHCHECK --interval=15s --timeout=5s --start-period=120s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4).status == 200 else 1)"]

CMD ["stopy", "serve", "--host", "0.0.0.0", "--port", "8000"]
