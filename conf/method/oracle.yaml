# Privileged reference planner: reads the true obstacle map, pose and goal; transmits nothing.
name: oracle
