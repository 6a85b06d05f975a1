"""Platform simulator: flies the plan on sim time, battery and solar harvest, raw SAR echo synthesis and a rate-limited downlink; the platform_sim node."""
