# Server + simulated scanner + frame viewer + browser viewer:  docker compose -f docker/compose.yaml up
# then open http://127.0.0.1:8080/ (the browser viewer of the scanner's live dataset).
services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: cube3:latest
    command: ["serve", "--host", "0.0.0.0", "--port", "50051"]
    ports:
      - "127.0.0.1:50051:50051"
  scanner:
    image: cube3:latest
    command: ["scan", "--server", "server:50051", "--dataset", "live", "--simulate", "heart",
              "--size", "128", "--steps", "1000", "--rate", "5"]
    depends_on:
      server:
        condition: service_healthy
  viewer:
    image: cube3:latest
    command: ["view", "--server", "server:50051", "--dataset", "live", "--frames", "100000",
              "--output", "/home/cube3/frames"]
    depends_on:
      server:
        condition: service_healthy
  web:
    image: cube3:latest
    entrypoint: ["python", "-m", "cube3_app.web"]
    command: ["--server", "server:50051", "--host", "0.0.0.0", "--port", "8080", "--dataset", "live"]
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      server:
        condition: service_healthy
