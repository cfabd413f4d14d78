FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md alembic.ini* ./
COPY backend ./backend
COPY frontend ./frontend
COPY alembic ./alembic
RUN pip install --no-cache-dir .
ENV FESDASH_DATA_DIR=/data
VOLUME ["/data"]
EXPOSE 8000
# Inside the container the app must listen on all interfaces; compose publishes it on 127.0.0.1 only.
CMD ["fesdash", "serve", "--host", "0.0.0.0"]
