"""Tools that join a live bus as a third node beside the ECU and the plant: the injector,
the monitor, the frame sender, the UDS tester and the live panel."""
