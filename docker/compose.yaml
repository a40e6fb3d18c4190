# `docker compose -f docker/compose.yaml up --build` from the repository root.
services:
  stopy:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: stopy:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      # Set STOPY_API_KEY in the shell (or an .env file) to enable import and delete.
      STOPY_API_KEY: ${STOPY_API_KEY:-}
      STOPY_MAX_FOOTSTEPS: ${STOPY_MAX_FOOTSTEPS:-1000}
      # Server processes (about 190 MB each): up to one per core the container may use.
      STOPY_WORKERS: ${STOPY_WORKERS:-1}
    volumes:
      - stopy-data:/data
    restart: unless-stopped

volumes:
  stopy-data:
