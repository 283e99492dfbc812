"""The experiment's report: markdown and HTML with matplotlib figures (:func:`write_report`)."""

from __future__ import annotations

from .writer import conclusions, write_report

__all__ = ["conclusions", "write_report"]
