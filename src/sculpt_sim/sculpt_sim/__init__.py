"""The simulated cell: clay, simulated arm, fake_hardware, scripted expert, demonstrations."""
