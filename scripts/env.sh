# Shared by scripts/run and scripts/test: one target directory outside the clone, reused by
# every checkout on this machine (CI included), unless CARGO_TARGET_DIR is already set.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/scolio-studio/target}"
mkdir -p "$CARGO_TARGET_DIR"

# What the build needs that a fresh machine may lack. The Rust toolchain itself cannot be
# fetched here; it must already be installed (rustup).
need_toolchain() {
  if ! command -v cargo >/dev/null 2>&1; then
    echo "scolio-studio needs a Rust toolchain (cargo >= 1.95, from rustup)" >&2
    exit 1
  fi
  for component in rustfmt clippy; do
    if ! rustup component list --installed 2>/dev/null | grep -q "^$component"; then
      rustup component add "$component"
    fi
  done
}

# Debian packages the tests and the renderer need: Mesa's lavapipe (a Vulkan driver on the CPU),
# so the renderer works without a GPU. Installed only where missing.
need_packages() {
  local missing=()
  for pkg in "$@"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  done
  [ "${#missing[@]}" -eq 0 ] && return 0
  if ! command -v apt-get >/dev/null 2>&1; then
    echo "warning: cannot install ${missing[*]} (no apt-get); the renderer needs a Vulkan or GL driver" >&2
    return 0
  fi
  local sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  echo "installing ${missing[*]}" >&2
  $sudo apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null \
    || { $sudo apt-get update >/dev/null && $sudo apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null; }
}
# xvfb and xauth: the studio's window test runs under a virtual X display. chromium (and a
# font): tests/serve.rs opens `scolio serve`'s page in a headless browser.
# libegl1, libegl-mesa0, libgl1-mesa-dri: Mesa's OpenGL through EGL, for the renderer's GL test (the
# downlevel path of GL-only clinic PCs and VMs).
# slurmctld, slurmd, slurm-client, munge: tests/slurm.rs runs docs/slurm/sweep.sbatch on a real
# one-node Slurm that it starts and ends.
RENDER_PACKAGES=(mesa-vulkan-drivers libvulkan1 libegl1 libegl-mesa0 libgl1-mesa-dri xvfb xauth libxkbcommon-x11-0 chromium fonts-liberation python3 slurmctld slurmd slurm-client munge)

# Mesa's Vulkan loader asks libwayland for a session directory; on a machine without a login
# session (CI) give it a private one, so it does not print an error for every adapter probe.
if [ -z "${XDG_RUNTIME_DIR:-}" ]; then
  XDG_RUNTIME_DIR="$(mktemp -d -t scolio-xdg-XXXXXX)"
  chmod 700 "$XDG_RUNTIME_DIR"
  export XDG_RUNTIME_DIR
fi

# The shared target directory keeps test binaries that name their checkout (env!("CARGO_MANIFEST_DIR"))
# and cargo does not rebuild them when the same sources are built from another path, so a test
# would read the other checkout's files (or fail where it is gone). When this checkout is not the
# one that built the crate last, its own artifacts are cleaned (the dependencies are kept).
forget_other_checkout() {
  local stamp="$CARGO_TARGET_DIR/.scolio-checkout" here
  here="$(pwd -P)"
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" != "$here" ]; then
    echo "the target directory was last built from $(cat "$stamp"): cleaning scolio-studio's own artifacts" >&2
    cargo clean -p scolio-studio >/dev/null 2>&1 || true
  fi
  echo "$here" > "$stamp"
}
forget_other_checkout
