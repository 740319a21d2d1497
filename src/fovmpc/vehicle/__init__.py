"""The vehicle side: inner-loop commands (Eq. 1) and plants."""
