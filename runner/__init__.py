"""Co-simulation master on fmpy, MCAP logging, and the tools that consume the logs."""
