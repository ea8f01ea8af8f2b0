"""Deployment: Zenoh router, systemd integration, the one-command demo."""
