WALK and
