"""The report of a sweep, the top layer: built from the sweep folder's
plan.json (pycoupling.sweepplan) and run folders (pycoupling.results) alone,
with the pure estimators and charts of ``analysis``; nothing below imports it.

- sweep_report: report.md, the saturation table, flux laws, cross-code pairs;
- runs: the planned runs with their states, and their saturation analysis;
- study_report: the accuracy and stability sections;
- grain_report: the grain statistics section;
- markdown: numbers and tables as text;
- publish: a report copied into the project's docs/ with its figures.
"""
from .publish import publish_report
from .sweep_report import write_report

__all__ = ["publish_report", "write_report"]
