"""PTZ heads over serial VISCA (driver, codec, emulator)."""
