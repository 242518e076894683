"""Scripted baselines on the default scenario: ``python baselines/scripted_demo.py --out out/demo``.

A thin entry point to :func:`undulating_marl.cli.demo`; see ``--help``.
"""

from undulating_marl.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["demo", *__import__("sys").argv[1:]]))
