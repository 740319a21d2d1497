"""Writes src/fovmpc/solver/lanes_riccati.py: one stage of the Riccati recursion of
:func:`fovmpc.solver.lanes.direction_lanes` (that of :func:`fovmpc.solver.kernels.direction`, diagonal Q) as
straight-line code in one loop over a compile-time number of lanes, every index a constant offset into a flat
segment, so that LLVM vectorises the lane loop with the stage's intermediates in registers and proves the
accesses apart (docs/performance.md, "Batched across lanes"). Run it after changing the lanes' Riccati step:

    python benchmarks/gen_lanes_riccati.py
"""

from __future__ import annotations

from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "src" / "fovmpc" / "solver" / "lanes_riccati.py"
LANES = 32  # the lanes of the generated stage (a compile-time constant: the distances between accesses)


def at(arr: str, base: str | None, row: int) -> str:
    """``arr[row, l]`` of a flat segment (``base``: the stage's start, a uint64 local; None: no stage)."""
    off = row * LANES
    b = f"{base} + " if base else ""
    return f"{arr}[{b}ul + np.uint64({off})]"


def stage(update: bool) -> list[str]:
    o: list[str] = []
    e = o.append
    S = " " * 8
    e(f"{S}ul = np.uint64(l)")
    for r in range(9):
        for c in range(9):
            e(f"{S}P{r}_{c} = {at('P', None, 9 * r + c)}")
    for r in range(9):
        e(f"{S}p{r} = {at('p', None, r)}")
        e(f"{S}rp{r} = {at('rp', 'b9', r)}")
    for r in range(9):
        e(f"{S}pc{r} = p{r}" + "".join(f" - P{r}_{c} * rp{c}" for c in range(9)))
    for k in range(3):
        for c in range(9):
            e(f"{S}bp{k}_{c} = b0 * P{3 * k}_{c} + b1 * P{3 * k + 1}_{c} + b2 * P{3 * k + 2}_{c}")
    for k in range(3):
        for ll in range(k + 1):
            e(f"{S}huu{k}{ll} = r2_{k}{ll} + bp{k}_{3 * ll} * b0 + bp{k}_{3 * ll + 1} * b1 + bp{k}_{3 * ll + 2} * b2")
        lo = at("slo", "b3", k)
        hi = at("shi", "b3", k)
        e(f"{S}huu{k}{k} += mu_u * (1.0 / ({lo} * {lo}) + 1.0 / ({hi} * {hi}))")
        e(f"{S}hu{k} = {at('ru', 'b3', k)} + b0 * pc{3 * k} + b1 * pc{3 * k + 1} + b2 * pc{3 * k + 2}")
        for blk in range(0, 9, 3):
            e(f"{S}hux{k}_{blk} = bp{k}_{blk} + bp{k}_{blk + 2} * a20")
            e(f"{S}hux{k}_{blk + 1} = bp{k}_{blk} * a01 + bp{k}_{blk + 1} + bp{k}_{blk + 2} * a21")
            e(f"{S}hux{k}_{blk + 2} = bp{k}_{blk + 2}")
    e(f"{S}l00 = math.sqrt(huu00)")
    e(f"{S}l10 = huu10 / l00")
    e(f"{S}l20 = huu20 / l00")
    e(f"{S}l11 = math.sqrt(huu11 - l10 * l10)")
    e(f"{S}l21 = (huu21 - l20 * l10) / l11")
    e(f"{S}l22 = math.sqrt(huu22 - l20 * l20 - l21 * l21)")
    e(f"{S}i00 = 1.0 / l00")
    e(f"{S}i11 = 1.0 / l11")
    e(f"{S}i22 = 1.0 / l22")
    for c in range(9):
        e(f"{S}y0 = hux0_{c} * i00")
        e(f"{S}y1 = (hux1_{c} - l10 * y0) * i11")
        e(f"{S}y2 = (hux2_{c} - l20 * y0 - l21 * y1) * i22")
        e(f"{S}z2 = y2 * i22")
        e(f"{S}z1 = (y1 - l21 * z2) * i11")
        e(f"{S}z0 = (y0 - l10 * z1 - l20 * z2) * i00")
        for k in range(3):
            e(f"{S}K{k}_{c} = -z{k}")
            e(f"{S}{at('K', 'b27', 9 * k + c)} = K{k}_{c}")
    e(f"{S}y0 = hu0 * i00")
    e(f"{S}y1 = (hu1 - l10 * y0) * i11")
    e(f"{S}y2 = (hu2 - l20 * y0 - l21 * y1) * i22")
    e(f"{S}z2 = y2 * i22")
    e(f"{S}z1 = (y1 - l21 * z2) * i11")
    e(f"{S}z0 = (y0 - l10 * z1 - l20 * z2) * i00")
    for k in range(3):
        e(f"{S}kk{k} = -z{k}")
        e(f"{S}{at('kk', 'b3', k)} = kk{k}")
    if not update:
        return o
    for rb in range(0, 9, 3):
        for r in range(rb, rb + 3):
            for cb in range(rb, 9, 3):
                e(f"{S}Pn{r}_{cb} = P{r}_{cb} + a20 * P{r}_{cb + 2}")
                e(f"{S}Pn{r}_{cb + 1} = a01 * P{r}_{cb} + P{r}_{cb + 1} + a21 * P{r}_{cb + 2}")
                e(f"{S}Pn{r}_{cb + 2} = P{r}_{cb + 2}")
    for blk in range(0, 9, 3):
        for rr in range(3):
            r = blk + rr
            for c in range(r, 9):
                if rr == 0:
                    v = f"Pn{blk}_{c} + a20 * Pn{blk + 2}_{c}"
                elif rr == 1:
                    v = f"a01 * Pn{blk}_{c} + Pn{blk + 1}_{c} + a21 * Pn{blk + 2}_{c}"
                else:
                    v = f"Pn{blk + 2}_{c}"
                e(f"{S}v = {v}")
                if c == r:
                    e(f"{S}v += q2_{r}")
                e(f"{S}v += hux0_{r} * K0_{c} + hux1_{r} * K1_{c} + hux2_{r} * K2_{c}")
                if rr == 0 and c % 3 == 0:
                    e(f"{S}v += {at('Hp', 'h9', 3 * (r // 3) + c // 3)}")
                e(f"{S}{at('P', None, 9 * r + c)} = v")
                if c != r:
                    e(f"{S}{at('P', None, 9 * c + r)} = v")
    for blk in range(0, 9, 3):
        for rr in range(3):
            r = blk + rr
            e(f"{S}acc = {at('rx', 'h9', r)} + d{rr}0 * pc{blk} + d{rr}1 * pc{blk + 1} + d{rr}2 * pc{blk + 2}")
            e(f"{S}acc += hux0_{r} * kk0 + hux1_{r} * kk1 + hux2_{r} * kk2")
            e(f"{S}{at('p', None, r)} = acc")
    return o


def function(name: str, update: bool) -> str:
    what = "and the update of P, p from it" if update else "(the first stage: no update)"
    head = [
        "@njit(**BJIT)",
        f"def {name}(i, P, p, rp, ru, slo, shi, Hp, rx, K, kk, dyn, Q2, R2, mu_u):",
        f'    """Stage ``i``\'s gains on :data:`LANES` lanes {what}; the arrays are the flat segments of',
        "    :func:`fovmpc.solver.lanes.direction_lanes` (P (81·L,), p (9·L,), the per-stage ones (N·rows·L,))."
        '"""',
        "    b0 = dyn[3, 0]", "    b1 = dyn[3, 1]", "    b2 = dyn[3, 2]",
        "    a01 = dyn[0, 1]", "    a20 = dyn[2, 0]", "    a21 = dyn[2, 1]",
        f"    b3 = np.uint64(i * {3 * LANES})", f"    b9 = np.uint64(i * {9 * LANES})", f"    b27 = np.uint64(i * {27 * LANES})",
    ]
    if update:
        head.append(f"    h9 = np.uint64((i - 1) * {9 * LANES})")
    for rr in range(3):
        for c in range(3):
            head.append(f"    d{rr}{c} = dyn[{c}, {rr}]")
    for k in range(3):
        for ll in range(k + 1):
            head.append(f"    r2_{k}{ll} = R2[{k}, {ll}]")
    for r in range(9):
        head.append(f"    q2_{r} = Q2[{r}, {r}]")
    head.append(f"    for l in range({LANES}):")
    return "\n".join(head + stage(update)) + "\n"


def main() -> None:
    text = (
        '"""Generated by benchmarks/gen_lanes_riccati.py (do not edit): one stage of the Riccati recursion of\n'
        ":func:`fovmpc.solver.lanes.direction_lanes` as straight-line code over :data:`LANES` lanes (the lanes' and\n"
        'the scalar kernel\'s operations in their order; the indices constant offsets into flat segments)."""\n\n'
        "from __future__ import annotations\n\nimport math\n\nimport numpy as np\nfrom numba import njit\n\n"
        "from .lanes_jit import BJIT\n\n"
        '__all__ = ["LANES", "riccati_stage", "riccati_stage_first"]\n\n'
        f"#: The lanes of the generated stage (a compile-time constant).\nLANES = {LANES}\n\n\n"
        + function("riccati_stage", True) + "\n\n" + function("riccati_stage_first", False)
    )
    OUT.write_text(text)


if __name__ == "__main__":
    main()
