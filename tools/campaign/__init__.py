"""The safety campaign of the safe guidance (docs/safety.md): ``safety-campaign``."""
