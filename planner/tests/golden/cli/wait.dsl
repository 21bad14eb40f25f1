```python
select_path(0, "car_1")
wait(1, 2, "car_1")          # let car_2 come to a stop first
modify_translation(2, 0, -700, "car_1")   # into the parked cars: rejected
turn_left("car_1")
```
