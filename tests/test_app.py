"""service.app: the server process's garbage-collector setting (in a subprocess: it is process-wide)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_full_collection_freezes_its_survivors_and_frees_by_reference_count_still() -> None:
    script = textwrap.dedent(
        """
        import gc, weakref
        from service.app import freeze_after_full_collections, _freeze_survivors

        class Node:
            pass

        freeze_after_full_collections()
        freeze_after_full_collections()  # once per process
        assert gc.callbacks.count(_freeze_survivors) == 1
        gc.collect(1)  # a young collection freezes nothing
        before = gc.get_freeze_count()
        kept = [Node() for _ in range(5000)]
        gc.collect(1)
        assert gc.get_freeze_count() == before, "only a full collection freezes"
        gc.collect()
        frozen = gc.get_freeze_count()
        assert frozen >= before + 5000, (before, frozen)
        # a frozen object is still freed by its reference count
        probe = weakref.ref(kept[0])
        del kept
        assert probe() is None
        # and a full collection traverses only what was made since
        assert len(gc.get_objects(2)) < 5000
        print("ok", frozen - before)
        """
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok")
