"""What the HIL tests need before they start: SocketCAN vcan0 on the host, or a VM to get it."""

from __future__ import annotations

from tests.hil import run_in_vm
from tests.unavailable import unavailable


def require_vm() -> None:
    """Skip (fail under CI) unless a HIL VM is provisioned: kernel and virtme-ng found."""
    try:
        run_in_vm.find_kernel()
        run_in_vm.find_vng()
    except run_in_vm.HilSetupError as exc:
        unavailable(f"no vcan on this host and no HIL VM provisioned (make hil-setup): {exc}")


def require_vcan_somewhere() -> None:
    """vcan0 on the host, or a provisioned VM to get it in."""
    if not run_in_vm.host_has_vcan():
        require_vm()
