# A cluster worker image: the same install as `make install`, `otpipe` as entrypoint.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PREFECT_SERVER_ANALYTICS_ENABLED=false OTPIPE_HOME=/data/otpipe MUJOCO_GL=egl
RUN apt-get update && apt-get install -y --no-install-recommends make build-essential && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md Makefile ./
COPY src ./src
COPY tasks ./tasks
COPY flows ./flows
COPY conf ./conf
RUN make install PYTHON=python3 && ln -s /app/.venv/bin/otpipe /usr/local/bin/otpipe
ENV PATH=/app/.venv/bin:$PATH
ENTRYPOINT ["otpipe"]
CMD ["--help"]
