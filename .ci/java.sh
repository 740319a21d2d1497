#!/usr/bin/env bash
# Make sure a Java runtime is available for LCM's TCP service (fovmpc hil, tests/middleware).
# If `java` is absent, install a headless JRE with apt-get (Debian/Ubuntu); otherwise do nothing.
set -euo pipefail

if command -v java >/dev/null 2>&1; then
    echo "java.sh: $(java -version 2>&1 | head -n1)"
    exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
    echo "java.sh: java not found and apt-get unavailable; install a Java runtime (JRE 11+) by hand" >&2
    exit 1
fi

sudo=""
if [[ "$(id -u)" -ne 0 ]]; then
    if command -v sudo >/dev/null 2>&1; then
        sudo="sudo"
    else
        echo "java.sh: need root (or sudo) to install a JRE" >&2
        exit 1
    fi
fi

export DEBIAN_FRONTEND=noninteractive
# the JRE's post-install script needs this man directory on slim images
$sudo mkdir -p /usr/share/man/man1
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends default-jre-headless
echo "java.sh: installed $(java -version 2>&1 | head -n1)"
