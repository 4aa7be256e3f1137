"""The simulated robot behind the emulators: plant, sensors, scenarios, the real-time bridge, datasets."""
