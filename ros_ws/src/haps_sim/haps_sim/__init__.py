"""Platform simulator: flies the plan on sim time, battery and solar harvest, raw SAR echoes,
a rate-limited downlink; the platform_sim node."""
