"""The companion service: the asyncio shell around the session, its clock, logs and the OS."""
