"""The Khepera II serial protocol, shared by the driver (robot side: client) and the
serial emulator (robot side: server), so that both speak one definition."""
