# Sourced by install.sh and lock.sh: the torch/torchvision pair for this machine (timm needs
# torchvision, and the two must match). torchrl 0.15 needs torch >= 2.11.
# LIFT3D_TORCH overrides it, e.g. LIFT3D_TORCH="torch==2.11.0 torchvision==0.26.0" for a
# lock beside LeRobot 0.6.1 (torch < 2.12).
if [ -n "${LIFT3D_TORCH:-}" ]; then
    TORCH="$LIFT3D_TORCH"
else
    case "$(uname -m)" in
        x86_64) TORCH="torch==2.14.1 torchvision==0.29.1" ;;
        *) TORCH="torch>=2.11 torchvision>=0.26" ;;
    esac
fi
