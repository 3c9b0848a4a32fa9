"""What a scene is: systems, obstacles, the density rho, the Scenario, the LQR near the goal."""
