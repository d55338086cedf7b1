"""The closed loop on MuJoCo: the lock-step engine, its batch path, runs, friction compensation, metrics."""
