"""corob app layer: devices, the real-time loop, the viewer and Rerun logging."""
