"""Experiment only (not the product): every HopperSimulator applies the previous step's torques for the
first HOPPER_LATENCY_SUBSTEPS substeps of each step, the emulated robot's latency, in every process."""
import os

_L = int(os.environ.get("HOPPER_LATENCY_SUBSTEPS", "0"))
if _L > 0:
    try:
        from hopper_sim import simulator as _sim

        _orig_mixed = _sim.HopperSimulator._substeps_mixed
        _orig_reset = _sim.HopperSimulator.reset

        def _mixed(self, u_h, u_k):
            n = self._n_sub
            if n > _L:
                prev = getattr(self, "_lat_prev", (0.0, 0.0))
                try:
                    self._n_sub = _L
                    _orig_mixed(self, *prev)
                    self._n_sub = n - _L
                    _orig_mixed(self, u_h, u_k)
                finally:
                    self._n_sub = n
            else:
                _orig_mixed(self, u_h, u_k)
            self._lat_prev = (u_h, u_k)

        def _reset(self, *a, **k):
            self._lat_prev = (0.0, 0.0)
            return _orig_reset(self, *a, **k)

        _sim.HopperSimulator._substeps_mixed = _mixed
        _sim.HopperSimulator.reset = _reset
    except Exception as error:  # noqa: BLE001
        print(f"latency patch not applied: {error!r}")
