"""Hardware-abstraction layer: sensor and actuator interfaces and their backends."""
