"""Reporting: the fit report, figures, the 3-D view, residuals, data ranges, check and diff."""
