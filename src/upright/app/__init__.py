"""app: what people use — the command line, the demo, reports, figures and animations (no logic
that is not a library call)."""
