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
