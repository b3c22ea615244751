"""The vocabulary every layer shares: input channels, statuses, supervisor reasons, the vehicle and the
settings types. A leaf: it imports nothing of the project, and core, io, config and the daemon may all
import it (so that io needs no core, and core needs no one)."""
