# A Debian 12 image with fragflow built and tested: docker build -f docker/Dockerfile ..
FROM rust:1-bookworm
WORKDIR /fragflow
COPY scripts/bootstrap.sh scripts/bootstrap.sh
RUN scripts/bootstrap.sh
COPY . .
RUN cargo build --release --locked
ENTRYPOINT ["/fragflow/target/release/fragflow"]
CMD ["--help"]
