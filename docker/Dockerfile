# FDPE image: every FDPE service in one Debian 12 image, run as the non-root user fdpe.
# Build from the repository root (the build stage needs the apt mirror, hence --network host
# where the engine runs without masquerading, as the live test's engine does):
#   docker build --network host -f docker/Dockerfile -t fdpe .
# Where no debian:12 image can be pulled, scripts/docker-base-image.sh makes one (debootstrap).
FROM debian:12 AS build
COPY scripts/install-deps.sh /src/scripts/install-deps.sh
RUN bash /src/scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . /src
# The commit that --version names (the context has no .git): --build-arg FDPE_COMMIT=$(git rev-parse --short=12 HEAD)
ARG FDPE_COMMIT=unknown
# The Debian package (scripts/package.sh, CPack), which the runtime stage installs.
RUN cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/usr -DFDPE_BUILD_TESTS=OFF -DFDPE_BUILD_BENCH=OFF \
 && FDPE_COMMIT="$FDPE_COMMIT" cmake --build /build -j "$(nproc)" \
 && bash /src/scripts/package.sh /build /pkg \
 && mkdir /deb && cp /pkg/fdpe_*_amd64.deb /deb/

# The runtime: the fdpe package, whose dependencies apt pulls in (the shared libraries the
# binaries link), nothing to build with.
FROM debian:12
COPY --from=build /deb/ /tmp/deb/
RUN apt-get update -qq \
 && apt-get install -y --no-install-recommends -qq /tmp/deb/fdpe_*_amd64.deb \
 && rm -rf /var/lib/apt/lists/* /tmp/deb \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/fdpe --no-create-home fdpe \
 && install -d -o fdpe -g fdpe -m 0750 /var/lib/fdpe
USER fdpe
WORKDIR /var/lib/fdpe
# The compose file (fdpe-swarm compose) gives each service its command, e.g.
#   fdpe-agent --config /etc/fdpe/swarm.yaml --id 3 --state-dir /var/lib/fdpe/agent-3 --out /var/lib/fdpe/results
CMD ["fdpe-agent", "--help"]
