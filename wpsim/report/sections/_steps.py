"""The names of main-job steps that the sections added with issue 17 print (the sensitivity
study of Table III, the comparison of optimisers); their commands are
:meth:`wpsim.report.jobs.MainJob.step`'s."""

from __future__ import annotations

__all__ = ["COMPARE_OPTIMISERS", "SENSITIVITY"]

#: The names of the steps in data/main.toml (a test keeps them in step).
SENSITIVITY = "table3 sensitivity"
COMPARE_OPTIMISERS = "compare optimisers"
