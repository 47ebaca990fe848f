"""Tests of needlebot.controllers, on the linear surrogate of :mod:`.surrogate`."""
