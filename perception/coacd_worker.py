"""Child process of ``perception.decomposition``: ``python -m perception.coacd_worker in.json out.json``.

Input: ``{"vertices", "faces", "params"}``; output: the cache document of the parts. A crash
here (CoACD aborts on some meshes) only ends this process.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    import coacd
    import numpy as np

    from perception.decomposition import parts_doc

    inp, out = Path(argv[0]), Path(argv[1])
    doc = json.loads(inp.read_text())
    coacd.set_log_level("error")
    mesh = coacd.Mesh(np.asarray(doc["vertices"], dtype=float), np.asarray(doc["faces"], dtype=np.int64))
    p = doc["params"]
    parts = coacd.run_coacd(
        mesh,
        threshold=p["threshold"],
        max_convex_hull=p["max_convex_hull"],
        preprocess_resolution=p["preprocess_resolution"],
        resolution=p["resolution"],
        mcts_nodes=p["mcts_nodes"],
        mcts_iterations=p["mcts_iterations"],
        seed=p["seed"],
    )
    out.write_text(json.dumps(parts_doc([(np.asarray(v), np.asarray(f)) for v, f in parts])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
