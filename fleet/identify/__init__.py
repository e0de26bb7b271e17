

#: the name under which the first-order motor lag (plant.motor_lag, s) is fitted
LAG = "motor_lag"
