# FDPE image: every service in one Debian 12 image. Build from the repository root:
#   docker build -f docker/Dockerfile -t fdpe .
# Not exercised by CI (the CI machines run no Docker engine); see docker/README.md.
FROM debian:12 AS build
COPY scripts/install-deps.sh /src/scripts/install-deps.sh
RUN bash /src/scripts/install-deps.sh
COPY . /src
RUN cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DFDPE_BUILD_TESTS=OFF -DFDPE_BUILD_BENCH=OFF \
 && cmake --build /build -j "$(nproc)"

FROM debian:12
RUN apt-get update -qq \
 && apt-get install -y --no-install-recommends libfastrtps2.9 libyaml-cpp0.7 libspdlog1.10 gnuplot-nox \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /build/services/agent/fdpe-agent /build/services/datagen/fdpe-datagen \
                  /build/services/sim/fdpe-sim /build/services/swarm/fdpe-swarm /usr/local/bin/
COPY config /etc/fdpe
WORKDIR /var/lib/fdpe
ENTRYPOINT ["fdpe-agent"]
