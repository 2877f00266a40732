"""Check the reproduction's eight goals (docs/learner-study.md) on final runs: python tools/check_goals.py [RESULTS_DIR].

Reads ``<task>-<example>/summary.json`` under RESULTS_DIR (default: docs/results, the committed
seed-0 final runs) and prints, per goal, the measured figure and whether it holds; examples not
run yet are listed as "not run". tests/test_check_goals.py checks it on the committed runs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


def _curve(s: dict) -> dict[int, float]:
    return {int(r): f for r, f in s["success_curve"]}


def _within(s: dict, rollouts: int) -> int:
    return sum(1 for r in s["rollouts_to_success"] if r is not None and r <= rollouts)


def check(results: Path) -> list[tuple[str, str, bool | None]]:
    rows: list[tuple[str, str, bool | None]] = []

    def load(name: str) -> dict | None:
        path = results / name / "summary.json"
        return json.loads(path.read_text())["strategies"] if path.is_file() else None

    def majority(name: str, rollouts: int) -> None:
        st = load(name)
        if st is None:
            rows.append((f"{name}: a majority of FV-RS agents within {rollouts} rollouts", "not run", None))
            return
        n, fv = _within(st["fv"], rollouts), st["fv"]["agents"]
        rows.append(
            (f"{name}: a majority of FV-RS agents within {rollouts} rollouts", f"{n} of {fv}", n > fv / 2)
        )

    def fraction_at_least(name: str, others: tuple[str, ...]) -> None:
        st = load(name)
        names = {"pb": "PB-RS's", "none": "none's"}
        label = f"{name}: FV-RS's success fraction >= {' and '.join(names[o] for o in others)} at every test"
        if st is None:
            rows.append((label, "not run", None))
            return
        fv = _curve(st["fv"])
        worst = [(r, fv[r], o, _curve(st[o])[r]) for o in others for r in fv if fv[r] < _curve(st[o])[r]]
        text = (
            "always" if not worst else "; ".join(f"{o} {b:.3f} > {a:.3f} at {r}" for r, a, o, b in worst[:3])
        )
        rows.append((label, text, not worst))

    for name in ("push-paper", "pick-place-paper"):
        st = load(name)
        label = f"{name}: at least 3 of 8 FV-RS agents consistently successful within 300 rollouts"
        if st is None:
            rows.append((label, "not run", None))
        else:
            n = _within(st["fv"], 300)
            rows.append((label, f"{n} of {st['fv']['agents']}", n >= 3))
    fraction_at_least("push-paper", ("pb", "none"))
    st = load("push-paper")
    label = "push-paper: FV-RS's top-quartile d_a below PB-RS's and none's from rollout 100 on"
    if st is None:
        rows.append((label, "not run", None))
    else:
        tq = {o: {int(r): d for r, d in st[o]["top_quartile_d_a"]} for o in ("fv", "pb", "none")}
        bad = [r for r in tq["fv"] if r >= 100 and not all(tq["fv"][r] < tq[o][r] for o in ("pb", "none"))]
        rows.append((label, "always" if not bad else f"not at rollouts {bad}", not bad))
    fraction_at_least("pick-place-paper", ("pb",))
    majority("push-easy", 100)
    majority("push-hard", 300)
    majority("pick-place-second", 300)
    return rows


def main(results: Path) -> None:
    print("| goal | measured | holds |")
    print("| --- | --- | --- |")
    for goal, measured, ok in check(results):
        print(f"| {goal} | {measured} | {'-' if ok is None else 'yes' if ok else 'no'} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else RESULTS)
