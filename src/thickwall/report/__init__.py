"""The report: ``report.html`` with its pictures (:mod:`.html`, :mod:`.figures`)."""

from .html import write_report

__all__ = ["write_report"]
