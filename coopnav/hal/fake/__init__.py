from coopnav.hal.fake.config_fake import FakeHALConfig, FakeObstacle
from coopnav.hal.fake.fake import FakeFaults, FakeHAL

__all__ = ["FakeFaults", "FakeHAL", "FakeHALConfig", "FakeObstacle"]
