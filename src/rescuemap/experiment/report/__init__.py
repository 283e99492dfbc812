"""The experiment's report: markdown and HTML with matplotlib figures (:func:`write_report`), its conclusion
worded from the numbers (:func:`conclusions`)."""

from __future__ import annotations

from .conclusions import conclusions
from .writer import write_report

__all__ = ["conclusions", "write_report"]
