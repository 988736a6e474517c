schema: [1]
