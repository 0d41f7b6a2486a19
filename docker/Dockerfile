# FDPE image: every FDPE service in one Debian 12 image, run as the non-root user fdpe.
# Build from the repository root (the build stage needs the apt mirror, hence --network host
# where the engine runs without masquerading, as the live test's engine does):
#   docker build --network host -f docker/Dockerfile -t fdpe .
# Where no debian:12 image can be pulled, scripts/docker-base-image.sh makes one (debootstrap).
FROM debian:12 AS build
COPY scripts/install-deps.sh /src/scripts/install-deps.sh
RUN bash /src/scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . /src
RUN cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/usr -DFDPE_BUILD_TESTS=OFF -DFDPE_BUILD_BENCH=OFF \
 && cmake --build /build -j "$(nproc)" \
 && DESTDIR=/install cmake --install /build

# The runtime: the shared libraries the binaries link, nothing to build with.
FROM debian:12
RUN apt-get update -qq \
 && apt-get install -y --no-install-recommends -qq \
      libfastrtps2.9 libfastcdr1 libyaml-cpp0.7 libspdlog1.10 libfmt9 libssl3 libsystemd0 libhdf5-103-1 \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/fdpe --no-create-home fdpe \
 && install -d -o fdpe -g fdpe -m 0750 /var/lib/fdpe
COPY --from=build /install/usr/bin/ /usr/bin/
COPY --from=build /install/usr/share/fdpe/ /usr/share/fdpe/
COPY --from=build /install/etc/fdpe/ /etc/fdpe/
USER fdpe
WORKDIR /var/lib/fdpe
# The compose file (fdpe-swarm compose) gives each service its command, e.g.
#   fdpe-agent --config /etc/fdpe/swarm.yaml --id 3 --state-dir /var/lib/fdpe/agent-3 --out /var/lib/fdpe/results
CMD ["fdpe-agent", "--help"]
