"""What people run: the command line, the REPL, the browser server, plots and reports, a script's
synthesis run, the recording of what played, and tag suggestions."""
