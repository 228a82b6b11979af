"""The report: ``report.html`` (:mod:`.html`) with its interactive 3D view (:mod:`.view`, plotly,
inlined) and its printable pictures (:mod:`.figures`, matplotlib)."""

from .html import write_report
from .view import view_figure, view_html

__all__ = ["write_report", "view_html", "view_figure"]
