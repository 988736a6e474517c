name: x
? [a]
: b
