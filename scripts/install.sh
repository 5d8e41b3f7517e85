#!/usr/bin/env bash
# Installs everything casco-robot needs on a fresh Debian machine (run as root, or with sudo
# available for the system packages): Open3D's libusb, then a virtual environment in .venv
# with the package and its test extra. Safe to run again; it only adds what is missing.
# CASCO_LOCAL_VLM=1 also builds the local-vlm extra (llama-cpp-python from source, ~10 min on
# 2 cores; see docs/risk.md) for the text-only local model of the VLM risk estimator.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
pkgs=(libusb-1.0-0 libgomp1)
[ "${CASCO_LOCAL_VLM:-0}" = 1 ] && pkgs+=(build-essential)
for pkg in "${pkgs[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c constraints.txt -e '.[test]'
if [ "${CASCO_LOCAL_VLM:-0}" = 1 ]; then
  # A portable build: the default native one can emit instructions this CPU lacks ("Illegal instruction").
  CMAKE_ARGS="${CMAKE_ARGS:--DGGML_NATIVE=OFF -DGGML_AVX2=ON -DGGML_AVX512=OFF -DGGML_AMX_TILE=OFF -DGGML_AMX_INT8=OFF -DGGML_AMX_BF16=OFF}" \
    .venv/bin/python -m pip install -q -c constraints.txt -e '.[test,local-vlm]'
fi
