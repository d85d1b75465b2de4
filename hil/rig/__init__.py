"""The rig proper: the launcher and its processes, the in-process run, the paper comparison
runner, and the plant node with what it carries (frame faults, live injections, the command
guard, the watchdog, the device monitor, the trace writer)."""
