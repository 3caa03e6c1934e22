"""Run the mecjax benchmark suite (a thin wrapper of ``mecjax bench``).

    python experiments/benchmark.py --out docs/benchmark.json --plot docs/figures/throughput.png
    python experiments/benchmark.py --quick --out /tmp/quick.json

See ``docs/performance.md`` for what is measured and the results.
"""

import sys


def main(argv=None) -> int:
    from mecjax.cli import main as cli_main  # enables float64, as every mecjax command

    return cli_main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
