"""Pure numerics: no I/O, no asyncio, no logging, no CAN."""
