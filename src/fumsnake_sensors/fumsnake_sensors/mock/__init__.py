"""Mock hardware of fumsnake_sensors: link boards on a pty, an MJPEG camera on 127.0.0.1."""
