-- wrk as a caching client: each connection's thread sends back the last ETag it was given.
local tag = nil

request = function()
  if tag then
    wrk.headers["If-None-Match"] = tag
  end
  return wrk.format()
end

response = function(status, headers, body)
  local given = headers["etag"] or headers["ETag"]
  if given then
    tag = given
  end
end
