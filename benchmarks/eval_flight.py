"""Flight phases and foot clean-up on a split of real clips: see :mod:`stride.evaluation.feet`.

    python benchmarks/eval_flight.py --model unet --data DIR... --manifest cache/bandai/manifest.json
"""
import os

if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from stride.evaluation.feet import main

    raise SystemExit(main())
