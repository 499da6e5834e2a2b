# Sourced by install.sh and lock.sh: the torch/torchvision pair for this machine (timm needs
# torchvision, and the two must match). torchrl 0.15 needs torch >= 2.11.
case "$(uname -m)" in
    x86_64) TORCH="torch==2.14.1 torchvision==0.29.1" ;;
    *) TORCH="torch>=2.11 torchvision>=0.26" ;;
esac
