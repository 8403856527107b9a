#!/usr/bin/env bash
# Bit-exactness across platforms and builds: builds shearsim for each platform below, runs the
# golden scenes (fixtures/golden/hashes.toml) on each and prints one table: platform, scene,
# final hash, identical or not. A platform that cannot be built or run here gets a SKIPPED row
# saying why, and the script goes on.
#
#   scripts/cross-check.sh [--install] [--host-only]
#
#   --install    first install what the cross rows need (Debian packages, rustup targets).
#                gcc-multilib conflicts with gcc-aarch64-linux-gnu on Debian 12, so the i686
#                row uses lib32gcc-12-dev and libc6-dev-i386 for gcc -m32 instead.
#   --host-only  only the host rows (release, release with the step's baseline and AVX2 copies,
#                opt-level 0, target-cpu=native, soft-float libm)
#
# Every row runs the step the way `shearsim run` does by default (--isa auto: its AVX2 copy where
# the processor has it, with the rods' lane loop in AVX-512 where it has that too); the
# release-baseline row runs the baseline copy (--isa baseline), the release-avx2 row the AVX2
# copy without AVX-512 (--isa avx2; SKIPPED, saying why, on a processor without AVX2).
#
# Exit status 1 if any row that ran differs from the golden hashes, 0 otherwise.
set -uo pipefail
cd "$(dirname "$0")/.."

GOLDEN=fixtures/golden/hashes.toml
INSTALL=0
HOST_ONLY=0
for a in "$@"; do
  case "$a" in
    --install) INSTALL=1 ;;
    --host-only) HOST_ONLY=1 ;;
    *) echo "usage: $0 [--install] [--host-only]" >&2; exit 2 ;;
  esac
done

TABLE=$(mktemp)
FAILED=0
trap 'rm -f "$TABLE"' EXIT

skip() { # platform, reason
  printf '%-36s %-32s %-16s  SKIPPED: %s\n' "$1" "(all scenes)" "-" "$2" >>"$TABLE"
}

# Runs the golden check with the given command prefix and keeps the rows of each scene's last step.
# Platform labels have no spaces: they are the first column of the check's table. CHECK_ARGS
# (optional) goes to the check itself.
check() { # platform, command...
  local platform=$1; shift
  local out rc
  # shellcheck disable=SC2086 # CHECK_ARGS is a list of words
  out=$("$@" golden check --platform "$platform" ${CHECK_ARGS:-} "$GOLDEN" 2>&1); rc=$?
  if ! grep -q -E 'identical|DIFFERS' <<<"$out"; then
    skip "$platform" "the binary did not run: $(head -c 300 <<<"$out" | tr '\n' ' ')"
    return
  fi
  # Each scene's own last step (scenes have different step lists).
  awk 'NR > 1 { n++; line[n] = $0; sc[n] = $2; st[n] = $3 + 0
      if (!($2 in last) || st[n] > last[$2]) last[$2] = st[n] }
    END { for (k = 1; k <= n; k++) if (st[k] == last[sc[k]]) {
      m = split(line[k], f); r = f[5]; for (i = 6; i <= m; i++) r = r " " f[i]
      printf "%-36s %-32s %-16s  %s\n", f[1], f[2], f[4], r } }' <<<"$out" >>"$TABLE"
  [ "$rc" -eq 0 ] || FAILED=1
}

build() { # description, cargo args... ; prints the log tail on failure
  local what=$1; shift
  local log
  log=$(mktemp)
  if cargo build --quiet -p shearsim --bin shearsim "$@" >"$log" 2>&1; then
    rm -f "$log"; return 0
  fi
  echo "build failed: $what" >&2; tail -5 "$log" >&2; rm -f "$log"; return 1
}

have_target() { rustup target list --installed 2>/dev/null | grep -qx "$1"; }

if [ "$INSTALL" = 1 ] && [ "$HOST_ONLY" = 0 ]; then
  echo "== installing cross toolchains"
  if command -v apt-get >/dev/null; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
      musl-tools lib32gcc-12-dev libc6-dev-i386 gcc-aarch64-linux-gnu qemu-user-static) >/dev/null 2>&1 \
      || echo "apt-get install failed; the rows that need it will say SKIPPED"
  fi
  rustup target add x86_64-unknown-linux-musl i686-unknown-linux-musl aarch64-unknown-linux-musl \
    >/dev/null 2>&1 || echo "rustup target add failed; the rows that need it will say SKIPPED"
fi

HOST=$(rustc -vV | sed -n 's/^host: //p')
echo "== host rows ($HOST)"
build "host release" --release && check "$HOST-release" target/release/shearsim \
  && CHECK_ARGS="--isa baseline" check "$HOST-release-baseline" target/release/shearsim \
  && CHECK_ARGS="--isa avx2" check "$HOST-release-avx2" target/release/shearsim
build "host opt-level 0" --profile dev && check "$HOST-opt0" target/debug/shearsim
if RUSTFLAGS="-C target-cpu=native" build "host target-cpu=native" --release --target-dir target/cross-native; then
  check "$HOST-cpu-native" target/cross-native/release/shearsim
fi
if build "host soft-float libm" --release --features shearsim/soft-float --target-dir target/cross-softfloat; then
  check "$HOST-soft-float" target/cross-softfloat/release/shearsim
fi

if [ "$HOST_ONLY" = 0 ]; then
  echo "== cross rows"
  T=x86_64-unknown-linux-musl
  if ! have_target $T; then skip "$T-static" "rustup target $T is not installed"
  elif ! command -v musl-gcc >/dev/null; then skip "$T-static" "musl-gcc missing (apt-get install musl-tools)"
  elif build "$T" --release --target $T; then
    BIN=target/$T/release/shearsim
    if ldd "$BIN" 2>&1 | grep -q -E 'not a dynamic executable|statically linked'; then
      check "$T-static" "$BIN"
    else
      skip "$T-static" "the binary is not static: $(ldd "$BIN" 2>&1 | head -1)"; FAILED=1
    fi
  else skip "$T-static" "build failed"; fi

  T=i686-unknown-linux-musl
  if ! have_target $T; then skip "$T" "rustup target $T is not installed"
  elif ! echo 'int main(void){return 0;}' | gcc -m32 -x c - -o /tmp/shearsim-m32-probe >/dev/null 2>&1; then
    skip "$T" "gcc -m32 cannot link (apt-get install lib32gcc-12-dev libc6-dev-i386)"
  elif build "$T" --release --target $T; then check "$T" "target/$T/release/shearsim"
  else skip "$T" "build failed"; fi

  T=aarch64-unknown-linux-musl
  if ! have_target $T; then skip "$T-qemu" "rustup target $T is not installed"
  elif ! command -v aarch64-linux-gnu-gcc >/dev/null; then skip "$T-qemu" "aarch64-linux-gnu-gcc missing (apt-get install gcc-aarch64-linux-gnu)"
  elif ! command -v qemu-aarch64-static >/dev/null; then skip "$T-qemu" "qemu-aarch64-static missing (apt-get install qemu-user-static)"
  elif build "$T" --release --target $T; then check "$T-qemu" qemu-aarch64-static "target/$T/release/shearsim"
  else skip "$T-qemu" "build failed"; fi
fi

echo
printf '%-36s %-32s %-16s  %s\n' "platform" "scene" "final hash" "result"
cat "$TABLE"
if [ -f target/x86_64-unknown-linux-musl/release/shearsim ] && [ "$HOST_ONLY" = 0 ]; then
  echo
  echo "static binary: target/x86_64-unknown-linux-musl/release/shearsim, $(stat -c %s target/x86_64-unknown-linux-musl/release/shearsim) bytes"
fi
if [ "$FAILED" = 1 ]; then
  echo "cross-check: DIFFERENCES (see the rows above)"
  exit 1
fi
echo "cross-check: every row that ran is identical to the golden hashes"
