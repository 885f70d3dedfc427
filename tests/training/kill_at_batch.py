"""Run the CLI with every training run SIGKILLed at one batch: `python tests/training/kill_at_batch.py
EPOCH:BATCH train ...`. The resume tests use it to stop a run mid-epoch, through the
`on_batch` callback of `bench.training.train_run` (the training loop has no test hook)."""

from __future__ import annotations

import functools
import os
import signal
import sys

import bench.training
from bench.cli.main import main


def _kill_at(epoch: int, batch: int, at_epoch: int, at_batch: int) -> None:
    if (at_epoch, at_batch) == (epoch, batch):
        os.kill(os.getpid(), signal.SIGKILL)


if __name__ == "__main__":
    epoch, batch = (int(x) for x in sys.argv[1].split(":"))
    hook = functools.partial(_kill_at, epoch, batch)
    # `train` imports bench.training.train_run when it runs, so it finds this one
    bench.training.train_run = functools.partial(bench.training.train_run, on_batch=hook)
    sys.exit(main(sys.argv[2:]))
