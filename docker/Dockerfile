# fragflow in a Debian 12 image, built with the same bootstrap as the README:
#   docker build -f docker/Dockerfile -t fragflow .   (the fleet: docker compose -f docker/compose.yaml up)
# By default it serves on 0.0.0.0:8080 with SQLite on the /data volume, so FRAGFLOW_TOKEN must be
# set; any other command is a fragflow subcommand (compose.yaml runs `serve --no-execute` and
# `worker` on PostgreSQL). The proxy weights are downloaded into /data/cache on first start when
# FRAGFLOW_PROXY names none.
# Not built on the development machines (they have no Docker engine): kept thin over the tested
# scripts/bootstrap.sh and `cargo build`.
FROM rust:1-bookworm AS build
WORKDIR /fragflow
# What bootstrap installs first, in a layer of its own (kept while only the code changes).
COPY scripts/bootstrap.sh scripts/bootstrap.sh
COPY web/package.json web/package-lock.json web/
RUN scripts/bootstrap.sh
COPY . .
RUN scripts/bootstrap.sh && cargo build --release --locked \
    && mkdir -p /out/lib && cp -L .libtorch/lib/*.so* .libtorch/lib/../../nvidia/*/lib/*.so* /out/lib/ \
    && cp -L .mujoco/mujoco/libmujoco.so.* /out/lib/ && cp -rL .mujoco/dm_control/suite /out/dmc-suite \
    && cp target/release/fragflow /out/

FROM debian:bookworm-slim
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends librdkit1 rdkit-data libboost-serialization1.74.0 \
        libfontconfig1 fonts-dejavu-core ca-certificates libgomp1 && rm -rf /var/lib/apt/lists/*
COPY --from=build /out/lib /opt/fragflow/lib
COPY --from=build /out/dmc-suite /opt/fragflow/dmc-suite
COPY --from=build /out/fragflow /opt/fragflow/fragflow
ENV LD_LIBRARY_PATH=/opt/fragflow/lib XDG_CACHE_HOME=/data/cache FRAGFLOW_DMC_SUITE=/opt/fragflow/dmc-suite
VOLUME /data
EXPOSE 8080
ENTRYPOINT ["/opt/fragflow/fragflow"]
CMD ["serve", "--addr", "0.0.0.0:8080", "--db", "/data/fragflow.sqlite", "--data-dir", "/data"]
