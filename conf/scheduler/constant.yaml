# No schedule: the lr stays where the optimiser starts.
null
