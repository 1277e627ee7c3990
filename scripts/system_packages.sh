#!/usr/bin/env bash
# Debian packages the product uses when they are there: Graphviz's `dot` (diagram.svg), EGL/Mesa (headless
# VTK rendering of the overhead camera) and the AVR toolchain with the Arduino core (the test suite compile-checks
# the IMU relay sketch in hardware_interface/firmware/). Installed when this is Debian and we are root; otherwise
# this says what is missing and goes on: the product then writes diagram.dot and reports rendering as unavailable
# (and the sketch's compile check is skipped).
set -u
PACKAGES=(graphviz libegl1 libgl1-mesa-dri gcc-avr avr-libc arduino-core-avr)
missing=()
if command -v dpkg >/dev/null 2>&1; then
  for p in "${PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
else
  command -v dot >/dev/null 2>&1 || missing+=(graphviz)
fi
[ ${#missing[@]} -eq 0 ] && exit 0
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
  echo "installing Debian packages: ${missing[*]}"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null; } \
    || echo "warning: could not install ${missing[*]}; the product does without them"
else
  echo "note: ${missing[*]} not installed (needs root on Debian: apt-get install ${missing[*]}); the product does without them"
fi
exit 0
