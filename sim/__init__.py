"""The simulated world: vehicle model, targets, UWB sensor models, world service, devices, evaluation."""
