"""The viser dashboard, a client of the server API (built in the dashboard issue)."""
