"""``python -m gridnav.analysis.report RUN_DIR``: build the report, print the summary."""

from gridnav.analysis.report.build import main

if __name__ == "__main__":
    raise SystemExit(main())
