"""One workspace analysis in a fresh process, for `make bench` (clean peak memory): prints JSON.

python benchmarks/workspace_once.py SAMPLES [WORKERS]
"""

from __future__ import annotations

import json
import resource
import sys
import time

from edgegrasp.arm.spec import default_arm
from edgegrasp.workspace.analysis import analyse, iter_chunks, merge_chunks
from edgegrasp.workspace.sampling import WorkspaceConfig


def main() -> None:
    n = int(sys.argv[1])
    workers = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    spec = default_arm("right")
    cfg = WorkspaceConfig(samples=n)
    t0 = time.perf_counter()
    merged = merge_chunks(cfg, iter_chunks(spec, cfg, None, workers=workers))  # streaming: memory flat in N
    t1 = time.perf_counter()
    an = analyse(spec, cfg, merged)
    t2 = time.perf_counter()
    st = an.timings_s
    core = (t1 - t0) + st["merge"] + st["boundary_and_pseudo"] + st["fits_and_areas"]
    print(
        json.dumps(
            {
                "samples": n,
                "workers": workers,
                "fk_and_extraction_s": t1 - t0,
                **{f"{k}_s": v for k, v in st.items()},
                "target_pipeline_s": core,
                "analyse_total_s": t2 - t1,
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                "checks": an.checks,
                "volume_m3": an.volume_fit_m3,
                "volume_voxel_m3": an.volume_voxel_m3,
                "convergence": an.convergence,
                "outer_fit_rms_mm_median": sorted(1e3 * L.outer_fit.rms_m for L in an.layers if L.outer_fit)[
                    len(an.layers) // 2
                ],
            }
        )
    )


if __name__ == "__main__":
    main()
