#!/usr/bin/env bash
# Live camera tests against the kernel's own V4L2 test driver, vivid, inside a qemu VM.
#
# The host has no camera, so this boots a stock Debian kernel under qemu (TCG: no KVM needed)
# from a small initramfs holding busybox, the release `honeycombd`, v4l2-ctl, the media
# modules vivid needs and the scenario scripts. Each scenario prints one result line on the
# serial console; this script collects them and ends with `N passed, M failed`.
#
#   tests/vm/run.sh                 every scenario
#   tests/vm/run.sh formats faults  only the scenarios whose names are given
#   HC_VM_KEEP=1 tests/vm/run.sh    keep the build folder and the full console log
#
# Downloads (kernel and v4l-utils packages) are cached in tests/vm/cache/. See docs/vm-tests.md.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
cache="$here/cache"
# The whole boot, every scenario included, must end within this; a hung VM is a failure.
vm_time_limit="${HC_VM_TIME_LIMIT:-300}"
mkdir -p "$cache"

log() { printf 'vm: %s\n' "$*" >&2; }
die() { printf 'vm: %s\n0 passed, 1 failed\n' "$*" >&2; exit 1; }
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

t_start="$(now)"
export DEBIAN_FRONTEND=noninteractive

# --- host tools: qemu, a static busybox, cpio, modinfo --------------------------------------
apt_updated=0
apt_update_once() {
  if [ "$apt_updated" = 0 ]; then
    apt-get update -qq >/dev/null
    apt_updated=1
  fi
}
need=()
for pair in qemu-system-x86_64:qemu-system-x86 cpio:cpio modinfo:kmod; do
  command -v "${pair%%:*}" >/dev/null 2>&1 || need+=("${pair#*:}")
done
# The dynamic `busybox` package also provides /bin/busybox; the initramfs needs the static one.
dpkg -s busybox-static >/dev/null 2>&1 || need+=(busybox-static)
if [ ${#need[@]} -gt 0 ]; then
  log "installing ${need[*]}"
  apt_update_once
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
busybox=/bin/busybox
file -L "$busybox" 2>/dev/null | grep -q 'statically linked' ||
  ldd "$busybox" 2>&1 | grep -q 'not a dynamic' || die "$busybox is not statically linked"

# --- packages that are unpacked, never installed: the kernel and v4l2-ctl ------------------
# `apt-get download` writes into the current folder; its warning about the _apt sandbox user
# not reaching the folder is harmless.
fetch_deb() { # package → path of the cached .deb
  local pkg="$1" deb
  deb="$(ls "$cache/${pkg}_"*.deb 2>/dev/null | sort -V | tail -n 1 || true)"
  if [ -z "$deb" ]; then
    (cd "$cache" && { apt-get download -qq "$pkg" 2>/dev/null ||
      { apt_update_once && apt-get download -qq "$pkg" 2>/dev/null; }; }) ||
      die "cannot download Debian package $pkg"
    deb="$(ls "$cache/${pkg}_"*.deb | sort -V | tail -n 1)"
  fi
  printf '%s\n' "$deb"
}

kernel_pkg="$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ { print $2; exit }' || true)"
if [ -z "$kernel_pkg" ]; then
  apt_update_once
  kernel_pkg="$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/ { print $2; exit }')"
fi
[ -n "$kernel_pkg" ] || die "cannot tell which kernel package linux-image-amd64 depends on"
kver="${kernel_pkg#linux-image-}"
kernel_deb="$(fetch_deb "$kernel_pkg")"
kroot="$cache/unpacked/$(basename "$kernel_deb" .deb)"
if [ ! -d "$kroot/boot" ]; then
  log "unpacking $(basename "$kernel_deb")"
  rm -rf "$kroot.part" && mkdir -p "$kroot.part"
  dpkg-deb -x "$kernel_deb" "$kroot.part"
  # Keep only what the VM boots with: the unpacked tree is ten times the package.
  find "$kroot.part/lib/modules/$kver/kernel" -mindepth 1 -maxdepth 1 ! -name drivers -exec rm -rf {} +
  find "$kroot.part/lib/modules/$kver/kernel/drivers" -mindepth 1 -maxdepth 1 ! -name media -exec rm -rf {} +
  rm -rf "$kroot.part/usr"
  mv "$kroot.part" "$kroot"
fi
vmlinuz="$kroot/boot/vmlinuz-$kver"
moddir="$kroot/lib/modules/$kver"
[ -f "$vmlinuz" ] || die "no $vmlinuz in $kernel_deb"

v4lroot="$cache/unpacked/v4l-utils"
if [ ! -x "$v4lroot/usr/bin/v4l2-ctl" ]; then
  rm -rf "$v4lroot" && mkdir -p "$v4lroot"
  for pkg in v4l-utils libv4l-0 libv4lconvert0 libjpeg62-turbo; do
    dpkg-deb -x "$(fetch_deb "$pkg")" "$v4lroot"
  done
fi
log "packages ready ($(since "$t_start") s): $kernel_pkg, v4l-utils"

# --- the binaries ----------------------------------------------------------------------------
t_build="$(now)"
(cd "$repo" && cargo build --release --quiet --bin honeycombd) || die "cargo build --release failed"
cargo build --release --quiet --manifest-path "$here/helper/Cargo.toml" \
  --target-dir "$repo/target/vm-helper" || die "building tests/vm/helper failed"
hc="$repo/target/release/honeycombd"
vmhelper="$repo/target/vm-helper/release/vmhelper"
log "binaries built ($(since "$t_build") s)"

# --- initramfs -------------------------------------------------------------------------------
work="$(mktemp -d /tmp/honeycombd-vm.XXXXXX)"
if [ "${HC_VM_KEEP:-0}" = 1 ]; then
  log "keeping $work"
else
  trap 'rm -rf "$work"' EXIT
fi
root="$work/root"
mkdir -p "$root"/{bin,sbin,usr/bin,lib,lib64,proc,sys,dev,tmp,run,etc,modules,tests}

cp "$busybox" "$root/bin/busybox"
for app in $("$busybox" --list); do
  [ -e "$root/bin/$app" ] || ln -s busybox "$root/bin/$app"
done
# A stripped copy: the release profile keeps line tables for profiling, the VM needs none.
strip -o "$root/usr/bin/honeycombd" "$hc"
cp "$vmhelper" "$root/usr/bin/vmhelper"
cp "$v4lroot/usr/bin/v4l2-ctl" "$root/usr/bin/v4l2-ctl"

# Shared libraries as ldd resolves them (the v4l-utils ones from the unpacked packages).
copy_libs() {
  LD_LIBRARY_PATH="$v4lroot/usr/lib/x86_64-linux-gnu" ldd "$1" |
    awk '/=> \// { print $3 } /^\t\/lib/ { print $1 }' |
    while read -r lib; do
      dest="$root/lib/x86_64-linux-gnu/$(basename "$lib")"
      case "$lib" in /lib64/*) dest="$root$lib" ;; esac
      mkdir -p "$(dirname "$dest")"
      [ -e "$dest" ] || cp -L "$lib" "$dest"
    done
}
for bin in "$root/usr/bin/honeycombd" "$root/usr/bin/vmhelper" "$root/usr/bin/v4l2-ctl"; do
  copy_libs "$bin"
done
printf '/lib/x86_64-linux-gnu\n' >"$root/etc/ld.so.conf"

# The media modules vivid needs, in an order where each comes after its dependencies.
declare -A seen=()
order=()
add_module() {
  local name="$1" path dep
  [ -n "${seen[$name]:-}" ] && return 0
  seen[$name]=1
  # The package ships no modules.dep (depmod writes it on install), so look the file up.
  path="$(find "$moddir/kernel" -name "$name.ko*" -print -quit)"
  [ -z "$path" ] && path="$(find "$moddir/kernel" -name "$(printf '%s' "$name" | tr _ -).ko*" -print -quit)"
  [ -n "$path" ] || die "module $name not found in $kernel_pkg"
  for dep in $(modinfo -F depends "$path" | tr ',' ' '); do
    add_module "$dep"
  done
  cp "$path" "$root/modules/"
  order+=("$(basename "$path")")
}
add_module vivid
printf '%s\n' "${order[@]}" >"$root/modules/order"

cp "$here/init" "$root/init"
cp "$here/lib.sh" "$root/tests/lib.sh"
cp -r "$here/scenarios" "$root/tests/scenarios"
chmod +x "$root/init"

# Inputs some scenarios need, made on the host where it is fast: see prepare.sh.
mkdir -p "$root/tests/data"
HC="$hc" VMHELPER="$vmhelper" bash "$here/prepare.sh" "$root/tests/data" >"$work/prepare.log" 2>&1 ||
  log "prepare.sh failed (the scenarios that need its data will say so): $(tail -n 1 "$work/prepare.log")"

only="${*:-}"
printf '%s\n' "$only" >"$root/tests/only"
(cd "$root" && find . -print0 | cpio --null -o -H newc --quiet) >"$work/initramfs.cpio"
log "initramfs $(du -m "$work/initramfs.cpio" | cut -f1) MiB with ${#order[@]} modules ($(since "$t_start") s so far)"

# --- boot ------------------------------------------------------------------------------------
console="$work/console.log"
t_boot="$(now)"
set +e
timeout --kill-after=5 "$vm_time_limit" qemu-system-x86_64 \
  -accel tcg -m 1G -smp 2 -nographic -no-reboot -nic none \
  -kernel "$vmlinuz" -initrd "$work/initramfs.cpio" \
  -append "console=ttyS0 quiet loglevel=3 panic=-1 no_timer_check rdinit=/init" </dev/null 2>&1 |
  sed -u -e 's/\r$//' -e 's/^.*\(HCVM \)/\1/' | tee "$console" |
  grep --line-buffered '^HCVM RESULT' | sed -u 's/^HCVM RESULT /vm: /' >&2
qemu_status="${PIPESTATUS[0]}"
set -e
log "VM ran $(since "$t_boot") s (qemu exit status $qemu_status)"

# --- results ---------------------------------------------------------------------------------
passed=0
failed=0
printf '\n%-22s %-6s %7s  %s\n' scenario result seconds reason
while read -r _ _ name verdict secs reason; do
  printf '%-22s %-6s %7s  %s\n' "$name" "$verdict" "$secs" "$reason"
  if [ "$verdict" = PASS ]; then passed=$((passed + 1)); else failed=$((failed + 1)); fi
done < <(grep '^HCVM RESULT ' "$console" || true)

# Failed scenarios send the tail of their own log; show it, it is all CI keeps.
if grep -q '^HCVM LOG ' "$console"; then
  printf '\nlogs of the failed scenarios:\n'
  grep '^HCVM LOG ' "$console" | sed 's/^HCVM LOG /  /'
fi

# A scenario without a result line was cut off by the time limit or a crash: it failed too.
for script in "$here"/scenarios/*.sh; do
  name="$(basename "$script" .sh)"
  name="${name#[0-9][0-9]-}"
  if [ -n "$only" ] && ! printf ' %s ' "$only" | grep -q " $name "; then continue; fi
  if ! grep -q "^HCVM RESULT $name " "$console"; then
    printf '%-22s %-6s %7s  %s\n' "$name" FAIL - "no result: the VM stopped first"
    failed=$((failed + 1))
  fi
done

if ! grep -q '^HCVM DONE' "$console"; then
  failed=$((failed + 1))
  if [ "$qemu_status" = 124 ] || [ "$qemu_status" = 137 ]; then
    printf 'VM                     FAIL   %7s  did not finish within %s s\n' "$(since "$t_boot")" "$vm_time_limit"
  else
    printf 'VM                     FAIL   %7s  stopped before the end (qemu status %s)\n' "$(since "$t_boot")" "$qemu_status"
  fi
  printf '\nlast console lines:\n'
  tail -n 30 "$console" | sed 's/^/  /'
fi
if [ "${HC_VM_KEEP:-0}" = 1 ]; then
  log "full console log: $console"
fi
log "total $(since "$t_start") s"
printf '%d passed, %d failed\n' "$passed" "$failed"
[ "$failed" = 0 ] && [ "$passed" -gt 0 ]
