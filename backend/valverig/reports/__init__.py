"""Reports and exports: plots (matplotlib, Agg), and later CSV, MDF4 and PDF."""
