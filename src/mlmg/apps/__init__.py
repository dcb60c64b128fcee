"""What people run: the command line, the REPL, the browser server, plots and reports."""
