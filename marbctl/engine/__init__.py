"""Running a swarm: the compiled cycle kernel, the pymunk reference world, the evolution schedule."""
