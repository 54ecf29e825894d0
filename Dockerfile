FROM python:3.11-slim-bookworm
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libegl1 libgl1 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml constraints.txt README.md ./
COPY backend ./backend
COPY sim ./sim
COPY frontend ./frontend
COPY migrations ./migrations
COPY alembic.ini ./
RUN pip install --no-cache-dir -c constraints.txt -e .
ENV HULLSCAN_DATA_DIR=/data
EXPOSE 8000 8080
CMD ["hullscan", "run", "--host", "0.0.0.0"]
