# occsim job service: `docker build -t occsim .` then
#   docker run -p 8080:8080 -v occsim-data:/data occsim
# Build stage: the full Rust toolchain; only the binary leaves it.
FROM rust:1-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY migrations ./migrations
COPY benches ./benches
RUN cargo build --release --locked --bin occsim

# Runtime stage: slim Debian, the binary, an unprivileged user, the database on a volume.
FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin occsim \
    && mkdir -p /data \
    && chown occsim:occsim /data
COPY --from=build /src/target/release/occsim /usr/local/bin/occsim
USER 10001:10001
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8080
# No curl in the slim image: bash's /dev/tcp asks /healthz directly.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /healthz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q '\"ok\"' <&3"]
ENTRYPOINT ["occsim"]
CMD ["serve", "--addr", "0.0.0.0:8080", "--db", "/data/occsim.db"]
