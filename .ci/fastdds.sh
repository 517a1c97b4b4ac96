#!/usr/bin/env bash
# What tests/ros2/test_fastdds.py needs to build its Fast DDS peer, from Debian: Fast DDS 2.9 and
# Fast CDR (libfastrtps-dev, libfastcdr-dev), cmake and a C++ compiler. Installed only in CI
# (CI=true) and only what is missing, with sudo when not root. A failed install only warns: the
# test then skips, naming what is missing. No Java: the peer's types are generated and committed.
set -uo pipefail

[[ "${CI:-}" == "true" ]] || exit 0
missing=()
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v c++ >/dev/null 2>&1 || missing+=(g++)
compgen -G "/usr/lib/*/cmake/fastrtps/fastrtps-config.cmake" >/dev/null || missing+=(libfastrtps-dev)
compgen -G "/usr/lib/*/cmake/fastcdr/fastcdr-config.cmake" >/dev/null || missing+=(libfastcdr-dev)
[[ ${#missing[@]} -eq 0 ]] && exit 0

sudo=""
[[ $(id -u) -ne 0 ]] && command -v sudo >/dev/null && sudo="sudo"
if ! { $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq \
    --no-install-recommends "${missing[@]}"; } >/tmp/ci-fastdds.log 2>&1; then
    echo "warning: could not install ${missing[*]} (see /tmp/ci-fastdds.log); the Fast DDS test will skip" >&2
fi
exit 0
