"""Compile every numba kernel of the project ahead of its first use, in parallel.

:mod:`telesurg_env.warmup` compiles the plant's kernel families (the single env, the
batched env, the replay). The identification has kernels of its own above the plant
(the loop law, :func:`baselines.pi.pi_law`; the regression's lag integrals in
:mod:`telesurg_ident.models`; the replay's period sums), which a fresh install
compiled in the first ``telesurg diagnose`` (a new user's first diagnosis took 20 s,
the next ones 6-10 s). This module adds them as one more family, run beside the
others: ``python -m telesurg.warmup`` after installing; the test suite runs it before
its workers start.
"""

from __future__ import annotations

from telesurg_env import warmup as env_warmup

__all__ = ["FAMILIES", "main", "warm"]


def _identification() -> None:
    """The identification's own kernels, by a diagnosis of a 3 s recording."""
    import warnings

    from telesurg_ident.diagnose import Diagnoser, Undecidable
    from telesurg_ident.generator import make_case

    rec = make_case(12, effect=None, encoder="fine", duration_s=3.0).recording
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (a 3 s record says it is short: not the point)
        try:
            Diagnoser(resimulate_closed_loop=False).fit(rec)
        except Undecidable:
            pass


#: The plant's families and the identification's.
FAMILIES = {**env_warmup.FAMILIES, "identification": _identification}


def warm(families: tuple[str, ...] | None = None, workers: int | None = None) -> dict:
    """:func:`telesurg_env.warmup.warm` over :data:`FAMILIES`."""
    return env_warmup.warm(families, workers, known=FAMILIES)


def main(argv: list[str] | None = None) -> int:
    """``python -m telesurg.warmup``: :func:`telesurg_env.warmup.main` over :data:`FAMILIES`."""
    return env_warmup.main(argv, known=FAMILIES, prog="python -m telesurg.warmup")


if __name__ == "__main__":
    raise SystemExit(main())
