#!/usr/bin/env bash
# Runs COMMAND inside a qemu guest whose kernel has SocketCAN, with vcan0 up.
#
#   .ci/vcan-qemu.sh [--timeout S] [--boot-timeout S] [--mem MB] [--smp N] [--cpu MODEL] -- COMMAND...
#
# The guest boots the installed Debian kernel (.ci/install-deps.sh installs it) with a small
# busybox initramfs (cached under ~/.cache/rths-vcan or $RTHS_VCAN_CACHE), sees the host's / over
# 9p, chroots into it, cd's to the current directory and runs COMMAND with the caller's PATH,
# VIRTUAL_ENV, HOME, LANG, PYTHONPATH and CI (TMPDIR is a tmpfs of the guest; TERM=dumb,
# NO_COLOR=1 unless PY_COLORS/FORCE_COLOR are set). The guest's console is this script's stdout;
# its exit status is COMMAND's. Status 124: the guest did not finish within the timeout (qemu is
# killed); 125: the harness failed (no kernel, bad arguments, guest never reported a status, or
# it did not boot: a guest that has not started COMMAND within --boot-timeout, 120 s, is killed and
# booted again, twice at most).
# REFERENCE section 5 says what works on these machines: TCG only (KVM hangs), no network device.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
timeout_s=900
boot_timeout=120
mem_mb=1536
smp=2
cpu=max  # numpy 2.x needs at least x86-64-v2; qemu64, the default, lacks it

usage() {
    echo "usage: $0 [--timeout S] [--boot-timeout S] [--mem MB] [--smp N] [--cpu MODEL] -- COMMAND..." >&2
    exit 125
}

while (($#)); do
    case "$1" in
        --timeout) timeout_s=${2:?--timeout needs seconds}; shift 2 ;;
        --boot-timeout) boot_timeout=${2:?--boot-timeout needs seconds}; shift 2 ;;
        --mem) mem_mb=${2:?--mem needs megabytes}; shift 2 ;;
        --smp) smp=${2:?--smp needs a CPU count}; shift 2 ;;
        --cpu) cpu=${2:?--cpu needs a qemu CPU model}; shift 2 ;;
        --) shift; break ;;
        *) usage ;;
    esac
done
(($#)) || usage
[[ "$timeout_s" =~ ^[0-9]+$ && "$boot_timeout" =~ ^[0-9]+$ && "$mem_mb" =~ ^[0-9]+$ && "$smp" =~ ^[0-9]+$ ]] || usage

log() { echo "vcan-qemu: $*" >&2; }
fail() { log "FAILED: $*"; exit 125; }

command -v qemu-system-x86_64 >/dev/null || fail "qemu-system-x86_64 missing: run .ci/install-deps.sh"
[[ -x /bin/busybox ]] || fail "/bin/busybox missing: run .ci/install-deps.sh"
kver=$(bash "$here/vcan/kernel-version.sh") || fail "no usable kernel: run .ci/install-deps.sh"
kernel=/boot/vmlinuz-$kver
moddir=/lib/modules/$kver

# Modules the guest needs; their dependencies come from modules.dep, in load order.
wanted=(virtio_pci 9pnet_virtio 9p can-raw vcan)

# Appends to $order the relative path of module $1 after those of its dependencies, once each.
declare -A seen=()
order=()
resolve() {
    local name=$1 line path deps d i
    line=$(grep -E "(^|/)${name//-/[-_]}\.ko(\.xz|\.zst|\.gz)?:" "$moddir/modules.dep" || true)
    if [[ -z "$line" ]]; then
        grep -qE "(^|/)${name//-/[-_]}\.ko$" "$moddir/modules.builtin" 2>/dev/null && return 0
        fail "module $name not found in $moddir"
    fi
    path=${line%%:*}
    [[ -n "${seen[$path]:-}" ]] && return 0
    read -r -a deps <<<"${line#*:}"
    for ((i = ${#deps[@]} - 1; i >= 0; i--)); do
        d=$(basename "${deps[i]}"); resolve "${d%%.ko*}"
    done
    seen[$path]=1
    order+=("$path")
}
for m in "${wanted[@]}"; do resolve "$m"; done

# Writes the initramfs (busybox, the init script, the modules in load order) to $1, atomically: a
# concurrent run sees the whole file or none.
build_initrd() {
    local out=$1 stage tmp p b
    stage=$(mktemp -d)
    mkdir -p "$stage/bin" "$stage/modules"
    cp /bin/busybox "$stage/bin/busybox"
    install -m 755 "$here/vcan/init" "$stage/init"
    : >"$stage/modules.order"
    for p in "${order[@]}"; do
        b=$(basename "$p"); b=${b%%.ko*}.ko
        case "$p" in
            *.ko.xz) xz -dc "$moddir/$p" >"$stage/modules/$b" ;;
            *.ko.zst) zstd -qdc "$moddir/$p" >"$stage/modules/$b" ;;
            *.ko.gz) gzip -dc "$moddir/$p" >"$stage/modules/$b" ;;
            *) cp "$moddir/$p" "$stage/modules/$b" ;;
        esac
        echo "$b" >>"$stage/modules.order"
    done
    tmp=$(mktemp "$out.XXXXXX")
    (cd "$stage" && find . | cpio -o -H newc --quiet | gzip -1) >"$tmp"
    mv "$tmp" "$out"
    rm -rf "$stage"
}

# Initramfs, cached by kernel version, busybox, init script and module list; a cached file that
# is not a whole gzip stream is built again.
cache=${RTHS_VCAN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rths-vcan}
mkdir -p "$cache"
key=$( { echo "$kver"; cat /bin/busybox "$here/vcan/init"; printf '%s\n' "${order[@]}"; } \
    | sha256sum | cut -c1-16)
initrd=$cache/initramfs-$kver-$key.cpio.gz
if [[ ! -s "$initrd" ]] || ! gzip -tq "$initrd" 2>/dev/null; then
    log "building $initrd"
    build_initrd "$initrd"
    # Old builds (another kernel or init); those of the last hour may belong to a running guest.
    find "$cache" -name 'initramfs-*' ! -path "$initrd" -mmin +60 -delete
fi

# Per-run directory on the shared host root: the command script in, the exit status out.
run=$(mktemp -d /var/tmp/rths-vcan.XXXXXX)
mkdir "$run/tmp"
qpid=""
cleanup() {
    [[ -n "$qpid" ]] && kill "$qpid" 2>/dev/null && wait "$qpid" 2>/dev/null
    rm -rf "$run"
}
trap cleanup EXIT
trap 'log "interrupted"; exit 130' INT TERM

{
    echo "#!/bin/bash"
    echo "# written by .ci/vcan-qemu.sh; run inside the guest, chrooted in the host root"
    for v in PATH VIRTUAL_ENV HOME LANG LC_ALL PYTHONPATH CI PY_COLORS FORCE_COLOR; do
        [[ -n "${!v:-}" ]] && printf 'export %s=%q\n' "$v" "${!v}"
    done
    printf 'export TMPDIR=%q PYTHONUNBUFFERED=1\n' "$run/tmp"
    # The guest console is a tty: no colour escapes in CI logs unless asked for (PY_COLORS=1).
    echo 'export TERM=dumb NO_COLOR=1'
    printf 'cd %q || exit 125\n' "$PWD"
    printf '%q ' "$@"
    echo
} >"$run/cmd.sh"

# The guest's kernel command line: quiet on the first boot; a retry shows the kernel's log, so a
# boot that hangs again says where.
quiet_append="console=ttyS0 quiet loglevel=3 panic=-1 rths.run=$run"
verbose_append="console=ttyS0 loglevel=7 panic=-1 rths.run=$run"

# Starts qemu in the background (sets qpid): $1 = CPU count, $2 = kernel command line.
start_guest() {
    local qemu=(qemu-system-x86_64 -accel tcg -cpu "$cpu" -smp "$1" -m "$mem_mb"
        -nographic -no-reboot -nic none -vga none
        -fw_cfg name=etc/sercon-port,string=0
        -kernel "$kernel" -initrd "$initrd" -append "$2"
        -virtfs local,path=/,mount_tag=hostroot,security_model=passthrough,multidevs=remap)
    # etc/sercon-port=0 keeps SeaBIOS's screen-clearing escapes out of the log; qemu warns about
    # the name (SeaBIOS only reads that one), so that single warning is dropped.
    timeout --kill-after=10 "$timeout_s" "${qemu[@]}" </dev/null \
        2> >(grep -v --line-buffered 'externally provided fw_cfg item names' >&2) &
    qpid=$!
}

# Waits until the guest has started the command (RUN/started) or qemu has exited: status 0; or
# until $boot_timeout s have passed: status 1.
wait_for_boot() {
    local waited=0
    while ((waited < boot_timeout)); do
        [[ -e "$run/started" ]] && return 0
        kill -0 "$qpid" 2>/dev/null || return 0
        sleep 1
        waited=$((waited + 1))
    done
    return 1
}

# A TCG guest boots in seconds, but one boot in CI hung before its init ran and printed nothing
# for the whole timeout. A boot that does not reach the command is killed and retried: once with
# the kernel's log on and a freshly built initramfs, then also on one vCPU (single-threaded TCG,
# no cross-CPU races).
attempts=("$smp|$quiet_append" "$smp|$verbose_append" "1|$verbose_append")
for ((a = 0; a < ${#attempts[@]}; a++)); do
    n=${attempts[a]%%|*}
    append=${attempts[a]#*|}
    log "booting $kernel under qemu (tcg, cpu $cpu x ${n}, ${mem_mb} MB, timeout ${timeout_s} s, attempt $((a + 1)) of ${#attempts[@]}): $*"
    rm -f "$run/started"
    if ((a == 1)); then
        # Nothing of the cache is trusted on a retry (the third boot reuses this build).
        initrd=$run/initramfs.cpio.gz
        build_initrd "$initrd"
    fi
    t0=$(date +%s%N)
    start_guest "$n" "$append"
    wait_for_boot && break
    log "the guest did not start the command within ${boot_timeout} s; killing qemu"
    kill "$qpid" 2>/dev/null || true
    wait "$qpid" 2>/dev/null || true
    qpid=""
done
[[ -n "$qpid" ]] || fail "the guest did not boot in ${#attempts[@]} attempts of ${boot_timeout} s each"

set +e
wait "$qpid"
qstatus=$?
set -e
qpid=""
elapsed_ms=$(( ($(date +%s%N) - t0) / 1000000 ))

if ((qstatus == 124 || qstatus == 137)); then
    log "FAILED: guest did not finish within ${timeout_s} s; qemu killed"
    exit 124
fi
if [[ ! -s "$run/rc" ]]; then
    fail "guest never reported an exit status (qemu exit $qstatus, $((elapsed_ms / 1000)).$(printf %03d $((elapsed_ms % 1000))) s); see the console above"
fi
status=$(<"$run/rc")
[[ "$status" =~ ^[0-9]+$ ]] || fail "guest reported a bad exit status '$status'"
log "guest command exited with status $status (qemu ran $((elapsed_ms / 1000)).$(printf %03d $((elapsed_ms % 1000))) s)"
exit "$status"
