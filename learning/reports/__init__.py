"""Reports of runs: ranking, top quartile, figures, Markdown."""
