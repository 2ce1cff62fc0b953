"""Plain-text and Markdown tables of run summaries."""

from __future__ import annotations


def _fmt(v, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def format_table(rows: list[dict], unit: str = "N·m") -> str:
    """Plain-text table of run summaries (the columns of ``underact reproduce``)."""
    cols = [("scenario", "scenario"), ("controller", "controller"), ("settled", "settled"),
            ("settling_time_s", "settling time (s)"), ("peak_abs_u", f"peak |u| ({unit})"),
            ("control_energy", "∫u² dt"), ("final_theta_hat_norm", "final ‖Θ̂‖"),
            ("divergence", "divergence")]
    table = []
    for r in rows:
        div = "-"
        if r.get("diverged"):
            div = f"{r['divergence_reason']} at t = {r['divergence_time_s']:.4g} s"
        table.append([_fmt(r.get(k)) if k != "divergence" else div for k, _ in cols])
    return _align([h for _, h in cols], table)


def _align(heads: list[str], rows: list[list[str]]) -> str:
    """Left-aligned plain-text columns with a rule under the header."""
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(heads)]
    out = ["  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)),
           "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(out)


def _markdown_table(rows: list[dict], unit: str = "N·m") -> str:
    text = format_table(rows, unit).splitlines()
    head = [c.strip() for c in _split_cols(text[0], text[1])]
    body = [[c.strip() for c in _split_cols(t, text[1])] for t in text[2:]]
    def esc(cells):
        return [c.replace("|", "\\|") for c in cells]

    lines = ["| " + " | ".join(esc(head)) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(esc(r)) + " |" for r in body]
    return "\n".join(lines)


def _split_cols(line: str, rule: str) -> list[str]:
    cols, pos = [], 0
    for seg in rule.split("  "):
        cols.append(line[pos:pos + len(seg)])
        pos += len(seg) + 2
    return cols
