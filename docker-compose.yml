# The deployment topology grows with the project (DESIGN section 2): today one
# service runs the main job; the sweeps issue adds the Dask scheduler and
# workers, PostgreSQL and an S3-compatible store, and the service issue the API.
services:
  demo:
    build:
      context: .
      dockerfile: deploy/Dockerfile
    command: ["demo", "--out", "/out"]
    volumes:
      - ./out:/out
