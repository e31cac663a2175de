"""Python client and CLI for the SSTS service; built in issue 4."""
