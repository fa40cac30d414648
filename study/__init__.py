"""The study: scenarios, runner, tables, figures and report writer (``python -m study``)."""
