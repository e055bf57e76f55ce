"""The robot interface (the paper's vendor-SDK steps as a Protocol) and its PyBullet implementation."""
