# linkavoid-server as a small non-root image.
#
#   docker build -f deploy/Dockerfile -t linkavoid-server .
#   docker run --rm -p 50051:50051 linkavoid-server
#
# Stage 1 builds the release binaries (with the workspace's rust-version, which a test of
# server/tests/cli.rs keeps in step); stage 2 carries only them (about 10 MB on top of the
# distroless base, which has glibc and CA certificates but no shell or package manager).

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p linkavoid-server --bins \
    && mkdir /out \
    && cp target/release/linkavoid-server target/release/linkavoid-health /out/

FROM gcr.io/distroless/cc-debian12:nonroot
COPY --from=build /out/ /usr/local/bin/
# Extra URDFs (and their meshes) can be mounted here and served with --robot NAME=/robots/...
WORKDIR /robots
USER nonroot:nonroot
# mimalloc returns freed pages to the system at once rather than after 10 ms of further
# allocation on the same thread (an idle server never got there): after clients that left
# 64 unread 3.5 MB answers, 110 MiB stayed resident by default, 36-39 MiB with this
# (server/tests/resources.rs); the step's figures did not move (linkavoid-bench).
ENV MIMALLOC_PURGE_DELAY=0
EXPOSE 50051
# The standard gRPC health service, through the bundled probe (no shell needed).
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
    CMD ["/usr/local/bin/linkavoid-health", "127.0.0.1:50051"]
# Listening beyond loopback: inside a cluster, give --tls-cert/--tls-key (mounted secrets) or
# keep the Service internal (the server warns when it serves plaintext beyond loopback).
ENTRYPOINT ["/usr/local/bin/linkavoid-server", "--listen", "0.0.0.0:50051"]
