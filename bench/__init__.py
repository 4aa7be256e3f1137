"""The simulated GOAT: a MuJoCo plant behind the drivers' emulators (issue 3)."""
