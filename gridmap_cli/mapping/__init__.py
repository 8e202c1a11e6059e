"""The build: from logs and settings to a map (planning, insertion, the kernel helper, info LOG)."""
