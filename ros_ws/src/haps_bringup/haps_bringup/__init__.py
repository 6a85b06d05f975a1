"""Mission configuration, the MCAP recorder and replayer, the single-process mission runner, reports and figures."""
