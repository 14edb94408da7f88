"""Helpers shared by the explorer's controller-level tests (imported by name, like tests/synth.py)."""
import time


def settle(ctl, timeout: float = 60.0) -> None:
    """Run controller updates until the worker is idle and its results are in."""
    end = time.monotonic() + timeout
    while True:
        ctl.update(0.0)
        if not ctl.worker.busy():
            ctl.update(0.0)
            if not ctl.worker.busy():
                return
        assert time.monotonic() < end, "worker did not settle"
        time.sleep(0.005)


def loaded_controller(ckpt, state):
    """A Controller on the in-process worker with a real Session (``.session``), the checkpoint
    loaded and every job settled."""
    from explorer.controller import Controller
    from explorer.jobs import Session, make_worker

    session = Session(embed_server=False)
    c = Controller(state, make_worker(session))
    c.load_checkpoint(ckpt)
    settle(c)
    c.session = session
    return c
