"""Organisations and their API tokens: who may call the service, and what they may see."""
