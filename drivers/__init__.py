"""Hardware drivers behind small interfaces (``drivers.interfaces``), and byte-exact fakes (``drivers.fake``)."""
