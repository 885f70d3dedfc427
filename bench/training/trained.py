"""A finished run as a method: the same `bench.core.method.Method` contract as the baselines.

`TrainedMethod(protocol, run_dir=..., map_loader=...)` draws each sample's raster with the
run's raster preset, runs the trained trunk and the head's decoding, keeps the 10 most
likely modes and maps them from the agent frame to the global frame, with the head's
per-sample diagnostics (MultiPath's residual norms) in the `PredictionBatch`. So a run
scores through `bench.evaluation.harness.evaluate_method` and `bench.core.scoring.Scorer` on any split of
its dataset, exactly as a baseline does; on the run's own cached validation split it gives
the same numbers as `bench.training.evaluate_run` (tested). The run is loaded by
`bench.training.rundir`, which reads the run's own files and opens no dataset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from bench.core.compute import Compute, Precision
from bench.core.errors import SetMismatchError
from bench.core.method import Method, PredictionBatch
from bench.core.protocols import Protocol
from bench.core.schema import MapGeometry, MapRef, Sample
from bench.inputs.raster import Rasterizer, get_raster_config
from bench.training.device import autocast, resolve_device
from bench.training.model import place_model
from bench.training.rundir import load_trained
from methods.data import model_batch, raster_tensor
from methods.head import decode_top_modes


class TrainedMethod(Method):
    """The predictions of the run in `run_dir` (see the module docstring).

    Args:
        protocol: the protocol of the split to predict; it must be the run's.
        seed: unused (a trained model is deterministic), kept for the contract.
        run_dir: a finished run folder (`trajset-bench train`, or the run store).
        map_loader: the adapter's `load_map`, for the rasters.
        device: where the forward passes run (`auto`, `cpu`, `cuda`, `cuda:N`).
        precision: their autocast dtype (`fp32`, `bf16`, `fp16`).
    """

    name: ClassVar[str] = "run"
    needs_maps: ClassVar[bool] = True

    def __init__(
        self,
        protocol: Protocol,
        *,
        seed: int = 0,
        run_dir: Path | str,
        map_loader: Callable[[MapRef], MapGeometry],
        device: str = "auto",
        precision: Precision = "fp32",
    ) -> None:
        super().__init__(protocol, seed=seed)
        self.run_dir = Path(run_dir)
        self.compute = Compute(device, precision)
        self.device = resolve_device(device)
        self.config, self.head, trunk, self.meta = load_trained(self.run_dir)
        self.trunk = place_model(self.head, trunk, self.device)
        if self.meta["protocol"] != protocol.name:
            raise SetMismatchError(
                f"the run was trained under protocol {self.meta['protocol']}, not {protocol.name}",
                path=self.run_dir / "run.json",
            )
        self.rasterizer = Rasterizer(get_raster_config(self.config.raster), map_loader)

    @torch.no_grad()
    def predict(self, samples: Sequence[Sample]) -> PredictionBatch:
        """(B, 10, T, 2) global-frame modes (metres) and (B, 10) probabilities (of the kept
        modes, summing to 1), most likely first, with the head's (B,) diagnostics."""
        images = torch.stack([raster_tensor(self.rasterizer.render(s)) for s in samples])
        states = torch.tensor([[s.speed_mps, s.accel_mps2, s.yaw_rate_radps] for s in samples], dtype=torch.float32)
        batch = model_batch({"image": images, "state": states}, self.device)
        with autocast(self.device, self.compute.precision):
            outputs = self.trunk(batch["image"], batch["state"])
        traj, probs, diagnostics = decode_top_modes(self.head, outputs.float())
        agent = traj.double().cpu().numpy()
        world = np.stack([s.to_global(agent[b]) for b, s in enumerate(samples)])
        kept = probs.double().cpu().numpy()
        # the kept modes' probabilities, renormalised to sum to 1 (ranks, hence metrics, unchanged)
        return PredictionBatch(
            world,
            kept / kept.sum(1, keepdims=True),
            {key: v.double().cpu().numpy() for key, v in diagnostics.items()},
        )
