#!/bin/sh
# The Debian packages the deploy tests need, installed with apt-get when missing (CI runs this as root):
#   iproute2  `ip netns` / veth for the drone-and-ground test (tests/deploy/test_two_hosts.py)
#   systemd   `systemd-analyze verify` of deploy/systemd/*.service
# Idempotent: exits 0 without touching apt when everything is there. CI_DEPS_DRY_RUN=1 only prints.
set -eu
missing=""
command -v ip >/dev/null 2>&1 || missing="$missing iproute2"
command -v systemd-analyze >/dev/null 2>&1 || missing="$missing systemd"
if [ -z "$missing" ]; then
    echo "ci-deps: iproute2 and systemd are present"
    exit 0
fi
echo "ci-deps: installing:$missing"
if [ -n "${CI_DEPS_DRY_RUN:-}" ]; then
    exit 0
fi
if [ "$(id -u)" != 0 ]; then
    echo "ci-deps: need root to install$missing (sudo $0)" >&2
    exit 1
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "ci-deps: no apt-get here; install$missing with the system's package manager" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
# shellcheck disable=SC2086
apt-get install -y -qq --no-install-recommends $missing
command -v ip >/dev/null && command -v systemd-analyze >/dev/null
echo "ci-deps: done"
