"""Jupyter kernels over IPC sockets, for every kernel the workflow starts.

It imports nothing of the package, so the papermill case script (:mod:`papermill_case`), which runs
without importing the package, loads it as its sibling module.
"""
from __future__ import annotations

import os
import uuid

from jupyter_client.manager import KernelManager
from jupyter_core.paths import jupyter_runtime_dir


class IPCKernelManager(KernelManager):
    """A local kernel over IPC sockets (files in Jupyter's runtime folder) instead of plain-text TCP.

    ipykernel warns at every start of a TCP kernel without encryption; a kernel on this machine
    needs no network socket at all.
    """

    def __init__(self, **kwargs):
        kwargs.setdefault("transport", "ipc")
        super().__init__(**kwargs)
        if self.transport == "ipc":  # sockets of its own: kernels started at once must not share "kernel-ipc"
            os.makedirs(jupyter_runtime_dir(), exist_ok=True)
            self.ip = os.path.join(jupyter_runtime_dir(), f"kernel-{uuid.uuid4().hex}-ipc")
