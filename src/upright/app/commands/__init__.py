"""One module per ``upright`` sub-command, each a function ``(args, log) -> exit code``;
:mod:`upright.app.cli` parses the line and dispatches."""
