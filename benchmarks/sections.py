"""Writing one benchmark's Markdown section into BENCHMARKS.md between its markers."""

from __future__ import annotations

from pathlib import Path


def write_section(path: Path, section: str, start_marker: str, end_marker: str) -> None:
    """Write ``section`` between the markers of ``path``, replacing an earlier one; keep the rest."""
    block = f"{start_marker}\n{section.rstrip()}\n{end_marker}\n"
    if not path.exists():
        path.write_text("# Benchmarks\n\n" + block, encoding="utf-8")
        return
    text = path.read_text(encoding="utf-8")
    a, b = text.find(start_marker), text.find(end_marker)
    if a >= 0 and b > a:
        rest = text[b + len(end_marker):].lstrip("\n")
        text = text[:a] + block + ("\n" + rest if rest else "")
    else:
        text = text.rstrip("\n") + "\n\n" + block
    path.write_text(text, encoding="utf-8")


def doc_benchmark_main(run, description: str, doc: str, argv=None) -> int:
    """The command line of a benchmark that writes its section into ``docs/<doc>``: ``--quick`` (prints
    only, unless ``--out``) and ``--out FILE``."""
    import argparse

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--quick", action="store_true", help="fewer runs (a smoke run; prints only unless --out)")
    ap.add_argument("--out", type=Path, default=None, help=f"Markdown file to update (default docs/{doc})")
    args = ap.parse_args(argv)
    default = Path(__file__).resolve().parent.parent / "docs" / doc
    out = args.out if args.out is not None else (None if args.quick else default)
    print(run(args.quick, out))
    return 0
