# HAPs-SAR mission image: the same two commands as the README, on a clean Debian + Python 3.11.
#   docker build -f docker/Dockerfile -t haps-sar .
#   docker run --rm -v "$PWD/outputs:/opt/haps/outputs" haps-sar scripts/mission.sh
#   docker run --rm haps-sar scripts/test.sh
FROM python:3.11-slim-bookworm

# util-linux gives flock (used by the bootstrap), procps gives pkill for the process tests.
RUN apt-get update \
 && apt-get install -y --no-install-recommends util-linux procps \
 && rm -rf /var/lib/apt/lists/*

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    HAPS_PYTHON=python3.11 \
    MPLBACKEND=Agg
WORKDIR /opt/haps

# Dependencies first, so a source change does not reinstall them. Both files, with the bootstrap's stamp
# (the image runs the tests too: requirements-dev.txt has pytest-timeout, which pytest.ini needs, and pytest-xdist,
# which scripts/test.sh needs).
COPY requirements.txt requirements-dev.txt scripts/bootstrap.sh ./bootstrap-cache/
RUN python3.11 -m venv .venv \
 && .venv/bin/pip install --quiet --disable-pip-version-check \
      -r bootstrap-cache/requirements.txt -r bootstrap-cache/requirements-dev.txt \
 && cat bootstrap-cache/requirements.txt bootstrap-cache/requirements-dev.txt | sha256sum | cut -c1-16 \
      > .venv/.requirements.stamp \
 && rm -rf bootstrap-cache

COPY . .
RUN bash -c '. scripts/bootstrap.sh'

# Every command runs in the bootstrapped environment (haps-plan, haps-mission, haps-replay on PATH):
#   docker run --rm haps-sar haps-plan --out outputs/plan
ENTRYPOINT ["scripts/in-env.sh"]
# The README's main command; the README's test command is `scripts/test.sh`.
CMD ["scripts/mission.sh"]
