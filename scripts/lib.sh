# shellcheck shell=bash disable=SC2034  # variables here are used by the sourcing scripts
# Shared helpers for scripts/test and scripts/build-web (source it, do not run it).
#
# Every ensure_* function is idempotent: it checks first and installs only what is
# missing, so a second run on the same machine installs nothing. The recipes follow
# shared/TOOLCHAIN.md (verified on Debian 12 with rustup stable):
#   - wasm32: rustup's own wasm32 target when installed (a developer laptop), else
#     Debian's rustc-web/cargo-web + rust-web-src building std itself (-Zbuild-std),
#     linked with lld-22's wasm-ld, in its own target dir (target/wasm).
#   - wasm-bindgen CLI at exactly the version of the `wasm-bindgen` crate in Cargo.lock.
#   - chromium + chromium-driver from Debian for wasm-bindgen-test and Playwright.

# Repository root, whatever the caller's cwd.
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export REPO_ROOT

# rustup's cargo and `cargo install`ed tools (wasm-bindgen) come first on PATH.
HOME="${HOME:-$(getent passwd "$(id -u)" | cut -d: -f6)}"
export HOME
CARGO_BIN="${CARGO_HOME:-$HOME/.cargo}/bin"
case ":$PATH:" in
*":$CARGO_BIN:"*) ;;
*) export PATH="$CARGO_BIN:$PATH" ;;
esac

WASM_TARGET=wasm32-unknown-unknown
# Debian route: lld 14 is too old for rustc-web's LLVM 22, use lld-22's wasm-ld.
DEBIAN_WASM_LD=/usr/lib/llvm-22/bin/wasm-ld
DEBIAN_WASM_PKGS=(rustc-web cargo-web rust-web-src lld-22)
# wasm-opt (Binaryen) shrinks the browser module after wasm-bindgen (Debian route only).
WASM_OPT_PKGS=(binaryen)
BROWSER_PKGS=(chromium chromium-driver fonts-dejavu-core)
CHROMIUM_BIN=/usr/bin/chromium
CHROMEDRIVER_BIN=/usr/bin/chromedriver

# ---------------------------------------------------------------- output and timing

# Prints a section header and starts its clock.
section() {
    SECTION_NAME="$*"
    SECTION_T0=$SECONDS
    printf '\n==================== %s ====================\n' "$*"
}

# Prints how long the current section took.
section_done() {
    printf -- '---- %s: done in %ss\n' "$SECTION_NAME" "$((SECONDS - SECTION_T0))"
}

log() { printf -- '-- %s\n' "$*"; }
die() {
    printf 'error: %s\n' "$*" >&2
    exit 1
}

# Runs a command as root (directly, or through sudo when not root).
as_root() {
    if [ "$(id -u)" -eq 0 ]; then
        "$@"
    elif command -v sudo >/dev/null 2>&1; then
        sudo "$@"
    else
        die "need root to run: $*"
    fi
}

# ---------------------------------------------------------------- apt packages

# True when the Debian package is fully installed.
pkg_installed() {
    dpkg -s "$1" 2>/dev/null | grep -q '^Status: install ok installed'
}

# Installs the given Debian packages that are missing; `apt-get update` only if any is.
ensure_apt() {
    if ! command -v dpkg >/dev/null 2>&1; then
        log "no dpkg here: not installing $*; the steps below need them installed"
        return 0
    fi
    local missing=() p
    for p in "$@"; do
        pkg_installed "$p" || missing+=("$p")
    done
    if [ ${#missing[@]} -eq 0 ]; then
        log "apt: already installed: $*"
        return 0
    fi
    log "apt: installing ${missing[*]}"
    as_root env DEBIAN_FRONTEND=noninteractive apt-get update -q
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
}

# ---------------------------------------------------------------- wasm toolchain

# Which wasm32 toolchain to use: "rustup" when rustup has the target's std, else
# "debian". TOFU_WASM_ROUTE=rustup|debian overrides the choice.
wasm_route() {
    if [ -n "${TOFU_WASM_ROUTE:-}" ]; then
        echo "$TOFU_WASM_ROUTE"
    elif command -v rustup >/dev/null 2>&1 &&
        rustup target list --installed 2>/dev/null | grep -qx "$WASM_TARGET"; then
        echo rustup
    else
        echo debian
    fi
}

# Target dir of the chosen route (the two compilers never share artefacts).
wasm_target_dir() {
    if [ "$(wasm_route)" = rustup ]; then
        echo "${CARGO_TARGET_DIR:-$REPO_ROOT/target}"
    else
        echo "$REPO_ROOT/target/wasm"
    fi
}

# The `wasm-bindgen` crate version that Cargo.lock holds (the CLI must match it).
locked_wasm_bindgen_version() {
    awk '$0 == "name = \"wasm-bindgen\"" { getline; gsub(/version = |"/, ""); print; exit }' \
        "$REPO_ROOT/Cargo.lock"
}

# The Debian packages the chosen wasm32 route needs (none for rustup's target).
wasm_toolchain_pkgs() {
    if [ "$(wasm_route)" = debian ]; then
        echo "${DEBIAN_WASM_PKGS[@]}"
    fi
}

# Installs the wasm32 compiler of the chosen route if missing.
ensure_wasm_toolchain() {
    local route
    route="$(wasm_route)"
    export TOFU_WASM_ROUTE="$route" # decided once for the rest of the run
    log "wasm32 route: $route"
    case "$route" in
    rustup) ;;
    debian)
        ensure_apt "${DEBIAN_WASM_PKGS[@]}"
        if [ ! -x /usr/bin/cargo ] || [ ! -x /usr/bin/rustc ]; then
            die "Debian cargo/rustc missing in /usr/bin (packages cargo-web, rustc-web)"
        fi
        [ -x "$DEBIAN_WASM_LD" ] || die "$DEBIAN_WASM_LD missing (package lld-22)"
        ;;
    *) die "TOFU_WASM_ROUTE must be rustup or debian, not '$route'" ;;
    esac
}

# Installs wasm-opt (Binaryen) from Debian if missing, as a best effort: where that cannot be
# done (no dpkg, not root and no password-less sudo, no package, offline) the module is built
# unoptimised, with a warning. It works the same, ~3 % larger (298.7 KB instead of 290.1).
ensure_wasm_opt() {
    if [ "$(wasm_route)" = rustup ]; then
        return 0 # build_web runs wasm-opt only on the Debian route
    fi
    if ! command -v wasm-opt >/dev/null 2>&1; then
        if [ "$(id -u)" -eq 0 ] || sudo -n true 2>/dev/null; then
            # A subshell: a failed install (ensure_apt dies) must not end the build.
            (ensure_apt "${WASM_OPT_PKGS[@]}") || log "WARNING: installing ${WASM_OPT_PKGS[*]} failed"
        fi
    fi
    if command -v wasm-opt >/dev/null 2>&1; then
        log "wasm-opt: $(command -v wasm-opt), $(wasm-opt --version)"
    else
        log "WARNING: wasm-opt not found: web/pkg will not be size-optimised (~299 KB instead of ~290 KB)"
    fi
}

# Installs wasm-bindgen-cli (wasm-bindgen + wasm-bindgen-test-runner) at the locked
# version, unless both binaries already report it. Never --locked: one of the CLI's
# locked dependencies is no longer on the registry (TOOLCHAIN.md).
ensure_wasm_bindgen_cli() {
    local want have_bg have_runner
    want="$(locked_wasm_bindgen_version)"
    [ -n "$want" ] || die "no wasm-bindgen entry in Cargo.lock"
    have_bg="$(wasm-bindgen --version 2>/dev/null | awk '{print $2}' || true)"
    have_runner="$(wasm-bindgen-test-runner --version 2>/dev/null | awk '{print $2}' || true)"
    if [ "$have_bg" = "$want" ] && [ "$have_runner" = "$want" ]; then
        log "wasm-bindgen-cli $want already installed"
        return 0
    fi
    log "wasm-bindgen-cli: have '${have_bg:-none}'/'${have_runner:-none}', need $want: installing"
    cargo install wasm-bindgen-cli --version "$want" --force
}

# Runs cargo for wasm32 with the chosen route: `wasm_cargo build -p tofu-core ...`.
# Extra environment (e.g. a test runner) passes through.
wasm_cargo() {
    local sub="$1"
    shift
    if [ "$(wasm_route)" = rustup ]; then
        cargo "$sub" --target "$WASM_TARGET" "$@"
    else
        # Debian's cargo and rustc, not rustup's: /usr/bin first for this command only.
        # RUSTC_BOOTSTRAP lets the stable rustc-web accept -Zbuild-std.
        env PATH="/usr/bin:$PATH" \
            RUSTC=/usr/bin/rustc RUSTDOC=/usr/bin/rustdoc RUSTC_BOOTSTRAP=1 \
            CARGO_TARGET_DIR="$(wasm_target_dir)" \
            CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_LINKER="$DEBIAN_WASM_LD" \
            /usr/bin/cargo "$sub" --target "$WASM_TARGET" -Zbuild-std=std,panic_abort "$@"
    fi
}

# ---------------------------------------------------------------- web build

# Size-optimised profile for the browser module (root Cargo.toml).
WASM_PROFILE=release-wasm

# Prints "<bytes> B (<gzip -9 bytes> B gzipped)" for a file.
size_line() {
    printf '%s B (%s B gzipped)' "$(wc -c <"$1" | tr -d ' ')" "$(gzip -9 -c "$1" | wc -c | tr -d ' ')"
}

# Builds tofu-core for wasm32 and runs wasm-bindgen into web/pkg (ES module for
# `<script type="module">`), then shrinks it with wasm-opt when there is one. Assumes
# ensure_wasm_toolchain, ensure_wasm_bindgen_cli and (optional) ensure_wasm_opt.
build_web() {
    local wasm out="$REPO_ROOT/web/pkg"
    local flags="${RUSTFLAGS:-}"
    local route
    route="$(wasm_route)"
    if [ "$route" != rustup ]; then
        # std is built from source on this route, so it can drop the panic-message
        # machinery: a panic aborts (as panic = "abort" already does) without formatting a
        # message. The core never panics by design; this saves ~27 KB (300 → 273 KB).
        # It also builds without the reference-types feature: wasm-bindgen then keeps JS
        # values in a JS-side table instead of a Wasm externref table, which Binaryen 108
        # (Debian's) does not round-trip (the page fails at Table.set), and the module is
        # smaller (298.7 KB against 300.0 KB before wasm-opt).
        # -Zlocation-detail=none drops the file/line/column records that #[track_caller]
        # code keeps for panic messages nobody formats here: 297,950 -> 297,452 B,
        # 120,227 -> 119,962 B gzipped (December 2026, after that month's input checks).
        flags="$flags -Zunstable-options -Cpanic=immediate-abort -Ctarget-feature=-reference-types -Zlocation-detail=none"
    fi
    (cd "$REPO_ROOT" && RUSTFLAGS="$flags" wasm_cargo build --profile "$WASM_PROFILE" -p tofu-core --lib)
    wasm="$(wasm_target_dir)/$WASM_TARGET/$WASM_PROFILE/tofu_core.wasm"
    [ -f "$wasm" ] || die "build produced no $wasm"
    rm -rf "$out"
    wasm-bindgen --target web --remove-name-section --remove-producers-section --out-dir "$out" "$wasm"
    if [ "$route" = rustup ]; then
        log "rustup route: the module keeps reference types, so wasm-opt is not run"
    elif command -v wasm-opt >/dev/null 2>&1; then
        # -O1 with dead-argument elimination, repeated until it converges; not -O2..-Oz.
        # Measured on this module (Binaryen 108, December 2026; bytes / gzip -9 bytes):
        #   none 307,658 / 121,309   -O1 298,702 / 120,667   -O1 --dae-optimizing
        #   --converge 294,634 / 118,960   -O2 285,183 / 126,517   -Oz 279,520 / 125,803.
        # -O2 and up are smaller but compress worse (their function reordering alone adds
        # ~5 KB gzipped), over the 120 KB gzipped budget. The features are those the module
        # uses; wasm-opt refuses a module that uses others, and a refusal (an older
        # Binaryen, a feature a newer rustc adds) leaves the module unoptimised, with a
        # warning, rather than failing the build.
        if wasm-opt -O1 --dae-optimizing --converge \
            --enable-bulk-memory --enable-sign-ext --enable-nontrapping-float-to-int \
            --enable-mutable-globals --enable-multivalue \
            "$out/tofu_core_bg.wasm" -o "$out/tofu_core_bg.opt.wasm"; then
            mv "$out/tofu_core_bg.opt.wasm" "$out/tofu_core_bg.wasm"
        else
            rm -f "$out/tofu_core_bg.opt.wasm"
            log "WARNING: wasm-opt failed: web/pkg is not size-optimised"
        fi
    fi
    log "cargo output   $wasm: $(size_line "$wasm")"
    log "web/pkg module $out/tofu_core_bg.wasm: $(size_line "$out/tofu_core_bg.wasm")"
    log "web/pkg glue   $out/tofu_core.js: $(size_line "$out/tofu_core.js")"
}
