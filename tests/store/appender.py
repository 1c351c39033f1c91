"""A separate writer process for the multi-process store tests (run as a script, not collected).

    python tests/store/appender.py URL SHIPMENT_ID NAME MODE [COUNT]

Modes (results go to stdout, one JSON object per line, flushed):
- lockstep: read lines "k" from stdin; try to append seq k with box_id "NAME-k"; answer
  {"seq": k, "result": "won" | "seq_conflict" | "box_conflict" | "closed"}. Stops at EOF.
- race: wait for one line on stdin ("go"), then append COUNT boxes "NAME-i" as fast as possible,
  catching up with placements(after_seq=...) on every SeqConflict; finally
  {"won": [seqs], "conflicts": n}.
- ack: append boxes "NAME-1", "NAME-2", ... forever, printing {"acked": seq, "box_id": ...} after each
  append returns (the parent kills this process with SIGKILL).
- open: wait for "go" on stdin, call open_store (creating the schema) and ping; print {"opened": true}.
"""

from __future__ import annotations

import json
import sys

from service.store import BoxIdConflict, SeqConflict, ShipmentClosed, open_store
from tests.store.factories import placement_row


def say(obj: object) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main(argv: list[str]) -> None:
    url, shipment_id, name, mode = argv[:4]
    count = int(argv[4]) if len(argv) > 4 else 0
    if mode == "open":
        sys.stdin.readline()
        opened = open_store(url, pool_size=1)
        opened.ping()
        opened.close()
        say({"opened": True})
        return
    store = open_store(url, pool_size=1)
    try:
        if mode == "lockstep":
            for line in sys.stdin:
                seq = int(line)
                try:
                    store.append_placement(placement_row(shipment_id, seq, f"{name}-{seq}"))
                    result = "won"
                except SeqConflict:
                    result = "seq_conflict"
                except BoxIdConflict:
                    result = "box_conflict"
                except ShipmentClosed:
                    result = "closed"
                say({"seq": seq, "result": result})
        elif mode == "race":
            sys.stdin.readline()
            last = max((r.seq for r in store.placements(shipment_id)), default=0)
            won: list[int] = []
            conflicts = 0
            for i in range(1, count + 1):
                while True:
                    try:
                        store.append_placement(placement_row(shipment_id, last + 1, f"{name}-{i}"))
                    except SeqConflict:
                        conflicts += 1
                        newer = store.placements(shipment_id, after_seq=last)
                        last = newer[-1].seq if newer else last
                        continue
                    last += 1
                    won.append(last)
                    break
            say({"won": won, "conflicts": conflicts})
        elif mode == "ack":
            seq = max((r.seq for r in store.placements(shipment_id)), default=0)
            while True:
                seq += 1
                store.append_placement(placement_row(shipment_id, seq, f"{name}-{seq}"))
                say({"acked": seq, "box_id": f"{name}-{seq}"})
        else:
            raise SystemExit(f"unknown mode {mode!r}")
    finally:
        store.close()


if __name__ == "__main__":
    main(sys.argv[1:])
