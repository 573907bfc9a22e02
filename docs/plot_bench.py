"""Plot trace time against triangle count from `quatrace bench --json F` (single-sphere rows).

    quatrace bench --repeat 3 --json bench.json && python3 docs/plot_bench.py bench.json docs/trace_vs_triangles.png
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

rows = [r for r in json.load(open(sys.argv[1])) if r["scene"].startswith("sphere-")]
rows.sort(key=lambda r: r["triangles"])
tris = [r["triangles"] for r in rows]
fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
ax.plot(tris, [r["trace_ms"] for r in rows], "o-", label="ray tracer (primary rays, packets)")
ax.plot(tris, [r["raster_ms"] for r in rows], "s--", label="rasterizer")
ax.set_xscale("log")
ax.set_xlabel("triangles (bumpy UV sphere, ~30 % of a 1920×1080 frame)")
ax.set_ylabel("ms per frame (median)")
ax.set_ylim(bottom=0)
ax.grid(True, which="both", alpha=0.3)
ax.legend()
ax.set_title("quatrace: time per frame against triangle count")
fig.tight_layout()
fig.savefig(sys.argv[2])
