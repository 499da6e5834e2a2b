# Sourced by install.sh and lerobot_venv.sh: `need_disk DIR GB WHAT` fails early, saying how much
# is free and what needs it, when DIR's file system has less than GB GiB free. pip's own
# "[Errno 28] No space left on device" comes minutes later and names neither.
# LIFT3D_SKIP_DISK_CHECK=1 skips the check.
need_disk() {
    local dir="$1" gb="$2" what="$3" free_kb
    [[ "${LIFT3D_SKIP_DISK_CHECK:-0}" == "1" ]] && return 0
    while [[ ! -e "$dir" ]]; do dir="$(dirname "$dir")"; done
    free_kb=$(df -Pk "$dir" | awk 'NR==2 {print $4}')
    if (( free_kb < gb * 1024 * 1024 )); then
        echo "$what needs about $gb GiB free on the file system of $dir; it has $(( free_kb / 1024 / 1024 )) GiB." >&2
        echo "  free space there (e.g. old virtual environments, pip's cache: pip cache purge), or set LIFT3D_SKIP_DISK_CHECK=1" >&2
        return 1
    fi
}
