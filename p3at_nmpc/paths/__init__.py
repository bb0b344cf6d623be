"""Following a planner's path: the route, its timing, path files."""
