"""Jupyter kernels over IPC sockets, for every kernel the workflow starts.

It imports nothing of the package, so the papermill case script (:mod:`papermill_case`), which runs
without importing the package, loads it as its sibling module.
"""
from __future__ import annotations

import os
import uuid

from jupyter_client.manager import KernelManager
from jupyter_core.paths import jupyter_runtime_dir

#: Seconds a kernel is given to exit after its shutdown request; after half of it, it is sent SIGTERM, at the
#: end SIGKILL (jupyter_client's ``shutdown_wait_time``, default 5 s). An ipykernel (7.4) kernel exits 0.03-0.06 s
#: after the request; now and then, though, its control thread is still flushing stdout into the IOPub
#: thread that the main thread has just stopped, and the two wait on each other until the SIGTERM at 2.5 s
#: (seen as stacks dumped in such a kernel: the main thread in ``IPKernelApp.close`` joining the control
#: thread, which sits in ``zmq.Socket.send`` from ``OutStream.flush``). That is 1-2 of 8 cases of a
#: papermill sweep. Every cell has run and every output has arrived by then, so the SIGTERM comes at 0.5 s.
SHUTDOWN_WAIT_S = 1.0
SHUTDOWN_POLL_S = 0.02  #: how often the kernel's exit is checked (jupyter_client polls every 0.1 s)


class IPCKernelManager(KernelManager):
    """A local kernel over IPC sockets (files in Jupyter's runtime folder) instead of plain-text TCP.

    ipykernel warns at every start of a TCP kernel without encryption; a kernel on this machine
    needs no network socket at all. Its exit is waited for :data:`SHUTDOWN_WAIT_S` at most.
    """

    def __init__(self, **kwargs):
        kwargs.setdefault("transport", "ipc")
        kwargs.setdefault("shutdown_wait_time", SHUTDOWN_WAIT_S)
        super().__init__(**kwargs)
        if self.transport == "ipc":  # sockets of its own: kernels started at once must not share "kernel-ipc"
            os.makedirs(jupyter_runtime_dir(), exist_ok=True)
            self.ip = os.path.join(jupyter_runtime_dir(), f"kernel-{uuid.uuid4().hex}-ipc")

    async def _async_finish_shutdown(self, waittime=None, pollinterval=SHUTDOWN_POLL_S, restart=False):
        await super()._async_finish_shutdown(waittime=waittime, pollinterval=pollinterval, restart=restart)
