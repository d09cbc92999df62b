"""Studies that reproduce the thesis and write reports (Markdown and HTML)."""
