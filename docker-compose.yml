services:
  app:
    build: .
    command: ["fesdash", "serve", "--host", "0.0.0.0"]
    environment:
      FESDASH_DATA_DIR: /data
      # FESDASH_STIMULATOR: "sciencemode2:/dev/ttyUSB0"
      # FESDASH_FORCE_SENSOR: "line:/dev/ttyACM0"
    volumes:
      - fesdash-data:/data
    ports:
      # Published on the loopback address only: put a TLS reverse proxy in front to leave the station.
      - "127.0.0.1:8000:8000"
    # To pass a serial stimulator and sensor through to the container, uncomment:
    # devices:
    #   - "/dev/ttyUSB0:/dev/ttyUSB0"
    #   - "/dev/ttyACM0:/dev/ttyACM0"
    restart: unless-stopped

volumes:
  fesdash-data:
