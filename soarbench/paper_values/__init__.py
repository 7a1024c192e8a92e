"""The paper's published tables as CSV (see README.md here); read by soarbench.report.tables."""
