# docker compose -f docker/compose.yaml up --build   ->  http://127.0.0.1:8000/
services:
  dashboard:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8000:8000"   # API + UI (localhost only; change deliberately to expose)
      - "127.0.0.1:8080:8080"   # viser live view
    volumes:
      - ../data:/data/runs                 # SQLite store and artifacts survive restarts
      - ${ACTEXPLORE_OBJECTS:-../../shared/objects}:/data/objects:ro
    restart: unless-stopped
    stop_grace_period: 20s
